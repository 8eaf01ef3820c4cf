"""uwb/measurement: one ranging result of the double-antenna UWB module for one tag (10 Hz per tag)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from schemas.base import Message


class UwbMeasurement(Message, frozen=True, kw_only=True):
    """One ranging block's result for one tag, as the initiator on the drone measured it.

    Angles are in the antenna's own frame: 0 straight ahead of the antenna face, positive clockwise seen
    from above (the same sense as NED yaw / FRD body). The follower applies the mounting (sign, yaw offset).
    """

    TYPE_NAME = "UwbMeasurement"
    VERSION = 1

    # stamp: s, when the report's last line ended (driver) or when the block was simulated (sim)
    block: Annotated[int, msgspec.Meta(ge=0, description="ranging block index; +1 per block (repeat: stale, jump: lost)")]
    tag: Annotated[str, msgspec.Meta(max_length=32, description="tag (responder) short address, e.g. '0x0001'")] = "0x0001"
    status: Annotated[str, msgspec.Meta(max_length=32, description="'ok', or the firmware's error status")] = "ok"
    range_m: Annotated[float, msgspec.Meta(ge=0.0, le=1000.0, description="slant (3-D) range, m; null: not measured")] | None = None
    aoa_rad: Annotated[float, msgspec.Meta(ge=-3.5, le=3.5, description="azimuth angle of arrival, rad, antenna frame, + clockwise; null: no valid angle")] | None = None
    pdoa_rad: Annotated[float, msgspec.Meta(ge=-7.0, le=7.0, description="phase difference of arrival (averaged, offset-corrected), rad; null: not reported")] | None = None
    elevation_rad: Annotated[float, msgspec.Meta(ge=-3.5, le=3.5, description="elevation angle (SDK 1.1 loc_el), rad, + up; null: not reported")] | None = None
    fom: Annotated[int, msgspec.Meta(ge=0, le=255, description="figure of merit of the angle (0: angle invalid); null: not reported")] | None = None
    rssi_dbm: Annotated[float, msgspec.Meta(ge=-200.0, le=50.0, description="received signal strength, dBm; null: not reported")] | None = None
    lost_blocks: Annotated[int, msgspec.Meta(ge=0, description="blocks missed since the previous sample of this tag")] = 0
