"""The base of every message, and the field types shared by several messages."""

from __future__ import annotations

import math
from typing import Annotated, ClassVar

import msgspec

# Seconds on the deployment's time base (UTC wall clock on hardware, simulation time in simulation).
Stamp = Annotated[float, msgspec.Meta(ge=0.0, description="time of validity (s) on the deployment's time base")]
# A unit quaternion (w, x, y, z), rotating body FRD into world NED.
Quaternion = Annotated[
    tuple[float, float, float, float],
    msgspec.Meta(description="attitude quaternion (w, x, y, z), body FRD -> world NED"),
]
Vector3 = tuple[float, float, float]


class Message(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=False):
    """Base of all samples. Subclasses set TYPE_NAME and VERSION; every sample carries ``stamp``."""

    TYPE_NAME: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1

    stamp: Stamp

    @classmethod
    def schema_id(cls) -> str:
        """``uwbf.<TypeName>/<version>``: the schema part of the Zenoh encoding."""
        return f"uwbf.{cls.TYPE_NAME}/{cls.VERSION}"

    def validate(self) -> None:
        """Checks that msgspec's type constraints cannot express; raises ValueError. Default: no NaN/inf anywhere."""
        # fast path (every sample on the bus passes here): plain floats and flat float tuples checked in one pass;
        # anything else, or a non-finite value, goes to the per-field check, which names the field
        for value in msgspec.structs.astuple(self):
            cls = value.__class__
            if cls is float:
                if not math.isfinite(value):
                    break
            elif cls is tuple:
                if not all(v.__class__ is float and math.isfinite(v) for v in value):
                    break
        else:
            return
        for name in self.__struct_fields__:
            _check_finite(name, getattr(self, name))


def _check_finite(name: str, value: object) -> None:
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"field `{name}` is not finite ({value!r}); use null for 'not set'")
    elif isinstance(value, tuple):
        for item in value:
            _check_finite(name, item)
