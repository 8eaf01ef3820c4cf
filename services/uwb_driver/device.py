"""Device set-up of the Qorvo initiator per firmware generation: the commands and how to check each reply.

Pure: ``setup_steps(...)`` builds the command list, ``check_reply(step, reply)`` judges one reply. The I/O
loop that sends them (with a timeout per command) is ``run_setup`` in ``services.uwb_driver.link``.

SDK 1.0: ``STOP``, ``PAVRG n``, ``PDOAOFF d`` (integer deg), ``ANTENNA name``, optional ``SAVE``,
``INITF 4 2400 100`` (positional: BPRF set, slot rstu, block ms). SDK 1.1: ``STOP``,
``CALKEY ant_pair0.ch<N>.pdoa.offset <Q11 rad>``, optional ``SAVE``, ``INITF -CHAN=5 -BLOCK=100 ...``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from services.uwb_driver.reports import Reply

ANTENNAS = ("NONE", "MAN5", "CPWING5", "CPWING9", "MONALISA5", "MONALISA9", "JOLIE5", "JOLIE9", "CUSTOM")
DEFAULT_INITF_10 = "4 2400 100"


class SetupError(RuntimeError):
    """A set-up command the device refused, answered wrongly, or did not answer; names the command."""


@dataclass(frozen=True)
class Step:
    command: str  # the line sent (without CR LF)
    expect: str  # "ok", or "js:<KEY>=<value>" for a JS reply carrying KEY with that value

    @property
    def name(self) -> str:
        return self.command.split()[0].upper()


def default_initf(generation: str, channel: int) -> str:
    return DEFAULT_INITF_10 if generation == "1.0" else f"-CHAN={channel} -BLOCK=100"


def pdoa_offset_q11(offset_deg: float) -> int:
    """A PDoA offset in degrees as the SDK 1.1 calibration key wants it: Q11 fixed-point radians."""
    return int(round(math.radians(offset_deg) * 2048.0))


def setup_steps(
    generation: str,
    pavrg: int = 10,
    pdoaoff_deg: int | None = None,
    antenna: str | None = "JOLIE5",
    save: bool = False,
    initf_args: str | None = None,
    channel: int = 5,
    diag: bool | None = None,
) -> list[Step]:
    """The set-up sequence; ``pdoaoff_deg`` / ``antenna`` / ``diag`` None: not sent (the device keeps its
    stored value). ``diag`` True on 1.0 adds RSSI and NLOS to every report (DIAG 1)."""
    if generation == "1.0":
        steps = [Step("STOP", "ok"), Step(f"PAVRG {int(pavrg)}", f"js:AVERAGE={int(pavrg)}")]
        if diag is not None:
            steps.append(Step(f"DIAG {1 if diag else 0}", "ok"))
        if pdoaoff_deg is not None:
            steps.append(Step(f"PDOAOFF {int(pdoaoff_deg)}", f"js:PDOAOFF_deg={int(pdoaoff_deg)}"))
        if antenna is not None:
            steps.append(Step(f"ANTENNA {antenna.upper()}", "ok"))
    elif generation == "1.1":
        steps = [Step("STOP", "ok")]
        if pdoaoff_deg is not None:
            steps.append(Step(f"CALKEY ant_pair0.ch{channel}.pdoa.offset {pdoa_offset_q11(pdoaoff_deg)}", "ok"))
    else:
        raise ValueError(f"unknown firmware generation {generation!r} (use 1.0 or 1.1)")
    if save:
        steps.append(Step("SAVE", "ok"))
    args = default_initf(generation, channel) if initf_args is None else initf_args.strip()
    steps.append(Step(f"INITF {args}".strip(), "ok"))
    return steps


def check_reply(step: Step, reply: Reply) -> str | None:
    """None if ``reply`` is the right answer to ``step``, else the error text (naming the command)."""
    if reply.kind == "error":
        return f"{step.command}: the device answered 'error'"
    if step.expect == "ok":
        if reply.kind == "ok":
            return None
        return f"{step.command}: expected 'ok', got {reply.text[:60]!r}"
    if step.expect.startswith("js:"):
        key, _, value = step.expect[3:].partition("=")
        if reply.kind != "js":
            return f"{step.command}: expected a JS reply with {key}, got {reply.text[:60]!r}"
        if key not in reply.data:
            return f"{step.command}: the JS reply lacks {key}: {reply.text[:60]!r}"
        if str(reply.data[key]) != value:
            return f"{step.command}: the device set {key}={reply.data[key]!r}, expected {value}"
        return None
    return f"{step.command}: unknown expectation {step.expect!r}"  # pragma: no cover
