"""Commands: a VehicleCommand action as COMMAND_LONG, and the tracker that owns retransmission and acks.

Acknowledgement rule (PX4 answers some commands twice, e.g. DO_SET_MODE OFFBOARD without a setpoint
stream: ACK 0 then ACK 1): the first final ACK (anything but IN_PROGRESS) opens a settle window
(``settle_s``, default 0.15 s); every further ACK of the same command within it replaces the result, and
STATUSTEXTs arriving until the window closes are the reason. The command's result is the LAST ack of the
window (so ACK 0 then ACK 1 reports temporarily_rejected). Only STATUSTEXTs that belong to the command go
into its result: PX4's texts for that command (``text_belongs``), arriving while it is pending (from its first
send to the end of its settle window); anything else ("[logger] ./log/...ulg", "Takeoff detected", a failsafe)
stays an event of its own (the gateway publishes every text as a status_text event anyway). IN_PROGRESS stops retransmission and waits up
to ``in_progress_timeout_s`` for the final ack. Without any ack the command is resent every ``retry_s``
with ``confirmation`` incremented, ``attempts`` times in all, then reported as timeout. A new command with
the same MAVLink command id supersedes a pending one (reported cancelled), because acks carry only the
command id. Pure: time is an argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import get_args

from pymavlink.dialects.v20 import common as mavlink

from schemas.vehicle import CommandResult
from services.px4_gateway.modes import AUTO_SUB_MODES, MAIN_AUTO, MAIN_OFFBOARD

# MAVLink's MAV_RESULT_CANCELLED (common.xml: a command cancelled by COMMAND_CANCEL); pymavlink 2.4.50 lacks it
MAV_RESULT_CANCELLED = getattr(mavlink, "MAV_RESULT_CANCELLED", 6)


def _result_names() -> dict[int, str]:
    """MAV_RESULT code -> schemas CommandResult, from pymavlink's enum (MAV_RESULT_DENIED -> "denied")."""
    known = set(get_args(CommandResult))
    names = {code: e.name.removeprefix("MAV_RESULT_").lower() for code, e in mavlink.enums["MAV_RESULT"].items()}
    names[MAV_RESULT_CANCELLED] = "cancelled"
    return {code: name for code, name in sorted(names.items()) if name in known}


MAV_RESULT_NAMES: dict[int, str] = _result_names()
MAV_RESULT_CODES: dict[str, int] = {name: code for code, name in MAV_RESULT_NAMES.items()}

_NAN = math.nan
_LOITER = next(k for k, v in AUTO_SUB_MODES.items() if v == "LOITER")
_CUSTOM = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)  # DO_SET_MODE p1: p2/p3 are PX4's main/sub mode


def command_for_action(action: str) -> tuple[int, tuple[float, float, float, float, float, float, float]]:
    """(MAV_CMD, params p1..p7) of a VehicleCommand action; raises KeyError for an unknown action."""
    table = {
        "arm": (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
        "disarm": (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
        "offboard": (mavlink.MAV_CMD_DO_SET_MODE, (_CUSTOM, float(MAIN_OFFBOARD), 0.0, 0.0, 0.0, 0.0, 0.0)),
        "hold": (mavlink.MAV_CMD_DO_SET_MODE, (_CUSTOM, float(MAIN_AUTO), float(_LOITER), 0.0, 0.0, 0.0, 0.0)),
        "land": (mavlink.MAV_CMD_NAV_LAND, (_NAN,) * 7),
    }
    return table[action]


# PX4's STATUSTEXTs that answer a command (commander, navigator; lower case, matched as prefixes). A
# land-detector text ("Takeoff detected", "Landing detected") or a log line never belongs to a command.
_TEXT_PREFIXES: dict[str, tuple[str, ...]] = {
    "arm": ("armed by", "arming denied", "arming refused", "arming not possible", "arm denied", "preflight fail",
            "not arming", "rejecting arming", "arming blocked"),
    "disarm": ("disarmed by", "disarming denied", "disarming refused", "disarm denied", "not disarming", "rejecting disarm"),
    # DO_SET_MODE: at most one is pending (acks name only the MAVLink command), so a generic mode text is its own
    "offboard": ("switching to offboard", "offboard", "mode switch", "mode not", "flight mode"),
    "hold": ("switching to hold", "hold", "loiter", "mode switch", "mode not", "flight mode"),
    "land": ("switching to land", "landing at", "land denied", "landing denied", "land at"),
    "takeoff": ("switching to takeoff", "takeoff denied", "takeoff failed", "takeoff not", "takeoff to", "takeoff at"),
}
_NEVER = ("takeoff detected", "landing detected", "[logger]", "failsafe")


def text_belongs(action: str, text: str) -> bool:
    """True if the STATUSTEXT ``text`` is PX4's answer to a command of this ``action``."""
    t = (text or "").strip().lower()
    if not t or t.startswith(_NEVER):
        return False
    return t.startswith(_TEXT_PREFIXES.get(action, ()))


def result_name(mav_result: int) -> str:
    """schemas CommandResult for a MAV_RESULT code (an unknown code counts as failed)."""
    return MAV_RESULT_NAMES.get(int(mav_result), "failed")


@dataclass
class Pending:
    command_id: int | None  # the VehicleCommand id; None for the gateway's own commands
    action: str
    mav_command: int
    params: tuple
    first_sent: float
    last_sent: float
    attempts: int = 1
    acks: list[int] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)
    settle_until: float | None = None
    in_progress_since: float | None = None

    @property
    def confirmation(self) -> int:
        return self.attempts - 1


@dataclass(frozen=True)
class Outcome:
    """The final result of one command."""

    command_id: int | None
    action: str
    mav_command: int
    result: str  # schemas CommandResult
    acks: tuple[int, ...]
    text: str
    attempts: int


class CommandTracker:
    """Pending COMMAND_LONGs by MAVLink command id."""

    def __init__(self, retry_s: float = 1.0, attempts: int = 3, settle_s: float = 0.15, in_progress_timeout_s: float = 10.0) -> None:
        self.retry_s = retry_s
        self.attempts = attempts
        self.settle_s = settle_s
        self.in_progress_timeout_s = in_progress_timeout_s
        self.pending: dict[int, Pending] = {}

    def submit(self, now: float, action: str, command_id: int | None = None, mav_command: int | None = None,
               params: tuple | None = None) -> tuple[Pending, list[Outcome]]:
        """Registers a command about to be sent at ``now``; returns it and the outcome of one it superseded."""
        if mav_command is None or params is None:
            mav_command, params = command_for_action(action)
        superseded: list[Outcome] = []
        old = self.pending.pop(mav_command, None)
        if old is not None:
            superseded.append(self._finish(old, "cancelled", extra="superseded by a newer command"))
        p = Pending(command_id, action, mav_command, tuple(params), first_sent=now, last_sent=now)
        self.pending[mav_command] = p
        return p, superseded

    def on_ack(self, now: float, mav_command: int, result: int) -> bool:
        """An ack arrived; True if it belonged to a pending command."""
        p = self.pending.get(int(mav_command))
        if p is None:
            return False
        p.acks.append(int(result))
        if int(result) == mavlink.MAV_RESULT_IN_PROGRESS:
            if p.in_progress_since is None:
                p.in_progress_since = now
        elif p.settle_until is None:
            p.settle_until = now + self.settle_s
        return True

    def on_status_text(self, now: float, text: str) -> bool:
        """A STATUSTEXT arrived: the reason of each pending command it belongs to (``text_belongs``, within the
        command's window: sent no later than ``now``, settle window not yet over). True if it went to one."""
        used = False
        for p in self.pending.values():
            if now < p.first_sent or (p.settle_until is not None and now > p.settle_until):
                continue
            if not text_belongs(p.action, text):
                continue
            used = True
            if text not in p.texts:
                p.texts.append(text)
        return used

    def poll(self, now: float) -> tuple[list[Pending], list[Outcome]]:
        """(commands to resend now, with attempts already incremented; commands that are finished)."""
        resend: list[Pending] = []
        done: list[Outcome] = []
        for key, p in list(self.pending.items()):
            if p.settle_until is not None:
                if now >= p.settle_until:
                    del self.pending[key]
                    done.append(self._finish(p, result_name(p.acks[-1])))
                continue
            if p.in_progress_since is not None:
                if now - p.in_progress_since >= self.in_progress_timeout_s:
                    del self.pending[key]
                    done.append(self._finish(p, "timeout", extra="no final ack after in_progress"))
                continue
            if now - p.last_sent >= self.retry_s:
                if p.attempts >= self.attempts:
                    del self.pending[key]
                    done.append(self._finish(p, "timeout", extra=f"no ack after {p.attempts} attempts"))
                else:
                    p.attempts += 1
                    p.last_sent = now
                    resend.append(p)
        return resend, done

    def cancel_all(self, reason: str) -> list[Outcome]:
        out = [self._finish(p, "cancelled", extra=reason) for p in self.pending.values()]
        self.pending.clear()
        return out

    @staticmethod
    def _finish(p: Pending, result: str, extra: str = "") -> Outcome:
        parts = list(p.texts)
        if extra:
            parts.append(extra)
        text = "; ".join(parts)
        if len(text) > 256:
            text = text[:253] + "..."
        return Outcome(p.command_id, p.action, p.mav_command, result, tuple(p.acks), text, p.attempts)
