"""deploy/ci-deps.sh: finds what is missing, installs nothing when all is there, refuses politely otherwise."""

from __future__ import annotations

import os
import shutil
import subprocess

from tests.conftest import REPO

SCRIPT = REPO / "deploy" / "ci-deps.sh"


def _path_without(tmp_path, hide: set[str]) -> str:
    """A PATH with only the basic tools the script uses, minus ``hide``."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("sh", "id", "echo", "ip", "systemd-analyze", "true"):
        if tool in hide:
            continue
        found = shutil.which(tool)
        if found:
            os.symlink(found, bin_dir / tool)
    return str(bin_dir)


def _run(path: str, **env):
    return subprocess.run(["sh", str(SCRIPT)], capture_output=True, text=True, timeout=120,
                          env={"PATH": path, **env})


def test_everything_present_is_a_no_op(tmp_path):
    if not (shutil.which("ip") and shutil.which("systemd-analyze")):
        import pytest

        pytest.skip("iproute2 or systemd missing here: the no-op case cannot be shown")
    r = _run(_path_without(tmp_path, set()))
    assert r.returncode == 0, r.stderr
    assert "present" in r.stdout and "installing" not in r.stdout


def test_names_exactly_the_missing_packages(tmp_path):
    r = _run(_path_without(tmp_path, {"ip", "systemd-analyze"}), CI_DEPS_DRY_RUN="1")
    assert r.returncode == 0
    assert "installing: iproute2 systemd" in r.stdout
    (tmp_path / "bin").rename(tmp_path / "old")
    r = _run(_path_without(tmp_path, {"systemd-analyze"}), CI_DEPS_DRY_RUN="1")
    assert "installing: systemd" in r.stdout and "iproute2" not in r.stdout


def test_without_apt_get_it_fails_with_a_reason(tmp_path):
    if os.geteuid() != 0:
        r = _run(_path_without(tmp_path, {"ip"}))
        assert r.returncode == 1 and "need root" in r.stderr
    else:
        r = _run(_path_without(tmp_path, {"ip"}))  # root, but the restricted PATH has no apt-get
        assert r.returncode == 1 and "no apt-get" in r.stderr
