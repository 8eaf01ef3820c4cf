"""The gateway rig fixture (tests/px4_gateway/rig.py)."""

from __future__ import annotations

import pytest

from tests.px4_gateway.rig import Rig


@pytest.fixture
def rig_factory(procs, router, bus, tmp_path):
    made = []

    def make(*args, **kw):
        r = Rig(procs, router, bus, tmp_path, *args, **kw)
        made.append(r)
        return r

    yield make
    for r in made:
        if r.emu is not None:
            r.emu.stop()
    for r in made:  # a handler that failed would be logged with its traceback
        assert "Traceback" not in r.gateway_log(), r.gateway_log()[-3000:]
