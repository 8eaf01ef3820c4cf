"""Typed publishers and subscribers over a Zenoh session.

Every sample is decoded and validated on arrival; an invalid one (malformed, wrong type, NaN, garbage) is
dropped, counted per key and warned about at a limited rate: a subscriber never dies of bad input.
Callbacks run on Zenoh's threads; ``Latest`` keeps the newest sample, ``Queue`` keeps them all (bounded).
A sample larger than ``MAX_SAMPLE_BYTES`` (the largest legitimate one is a few hundred bytes) is dropped and
counted before it is decoded or copied; the shipped Zenoh configs bound it at the routers too.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Generic, TypeVar

import zenoh

from schemas.base import Message
from schemas.codec import DecodeError, Format, decode, encode, encoding_for
from schemas.keys import VehicleKeys, type_for_key
from services.runtime.logs import RateLimitedLog, get_logger

M = TypeVar("M", bound=Message)

# keys whose samples must not be dropped under congestion (commands, results, operator requests)
_RELIABLE_TOPICS = {"vehicle/command", "vehicle/event", "follower/control"}

_PUT = zenoh.SampleKind.PUT
_UNKNOWN = object()  # a key whose type has not been looked up yet
_MAX_TYPED_KEYS = 4096  # keys whose type one subscription remembers

# the largest sample the bus accepts (payload bytes); every message of schemas/ is far below it
MAX_SAMPLE_BYTES = 16384


def undeclare_quietly(handle) -> None:
    """Undeclares a Zenoh subscriber, publisher, queryable or token; one already gone (its session closed) is fine."""
    try:
        handle.undeclare()
    except Exception:
        pass


@dataclass
class Received(Generic[M]):
    msg: M
    key: str
    received_monotonic: float  # time.monotonic() at arrival (for rates and ages in tools)


@dataclass
class BusStats:
    """Counters of one bus, for health reports."""

    received: collections.Counter = field(default_factory=collections.Counter)
    invalid: collections.Counter = field(default_factory=collections.Counter)
    oversize: collections.Counter = field(default_factory=collections.Counter)  # over MAX_SAMPLE_BYTES, not decoded
    published: collections.Counter = field(default_factory=collections.Counter)
    last_error: str = ""

    def as_dict(self) -> dict:
        return {
            "received": dict(self.received),
            "invalid": dict(self.invalid),
            "oversize": dict(self.oversize),
            "published": dict(self.published),
            "invalid_total": sum(self.invalid.values()) + sum(self.oversize.values()),
            "last_error": self.last_error,
        }


def blocks_by_default(key: str) -> bool:
    """Whether a publisher on ``key`` waits under congestion (commands, results, operator requests) rather than
    dropping the sample (streams, where the next sample supersedes a lost one)."""
    return key.split("/", 2)[-1] in _RELIABLE_TOPICS


class Publisher(Generic[M]):
    """Publishes one message type on one key. ``block``: wait when the network is congested (Zenoh BLOCK)
    instead of dropping the sample (DROP). Made by ``Bus.publisher``."""

    def __init__(self, bus: "Bus", key: str, msg_type: type[M], block: bool) -> None:
        self._bus = bus
        self.key = key
        self.msg_type = msg_type
        self.block = block
        self._pub = bus.session.declare_publisher(
            key,
            encoding=zenoh.Encoding(encoding_for(msg_type, bus.fmt)),
            congestion_control=zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP,
            express=True,
        )

    def put(self, msg: M) -> None:
        """Encodes (validating: raises ValueError for an invalid message, a bug in the caller) and sends."""
        if not isinstance(msg, self.msg_type):
            raise TypeError(f"{self.key} carries {self.msg_type.__name__}, not {type(msg).__name__}")
        payload = encode(msg, self._bus.fmt)
        self._pub.put(payload)
        self._bus.stats.published[self.key] += 1

    def undeclare(self) -> None:
        undeclare_quietly(self._pub)


class Latest(Generic[M]):
    """The newest valid sample on a key expression (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._value: Received[M] | None = None
        self.count = 0

    def _set(self, rec: Received[M]) -> None:
        with self._lock:
            self._value = rec
            self.count += 1

    def get(self) -> Received[M] | None:
        with self._lock:
            return self._value

    @property
    def msg(self) -> M | None:
        v = self.get()
        return None if v is None else v.msg


class Queue(Generic[M]):
    """Every valid sample, in order, up to ``maxlen`` (the oldest is dropped beyond it, and counted)."""

    def __init__(self, maxlen: int = 1000) -> None:
        self._dq: collections.deque[Received[M]] = collections.deque()
        self._maxlen = maxlen
        self._cond = threading.Condition()
        self.overflowed = 0

    def _put(self, rec: Received[M]) -> None:
        with self._cond:
            if len(self._dq) >= self._maxlen:
                self._dq.popleft()
                self.overflowed += 1
            self._dq.append(rec)
            self._cond.notify_all()

    def get(self, timeout: float | None = None) -> Received[M] | None:
        """The oldest sample, waiting up to ``timeout`` s; None if there is none by then."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while not self._dq:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self._cond.wait(remaining if remaining is not None else 0.2)
            return self._dq.popleft()

    def drain(self) -> list[Received[M]]:
        with self._cond:
            items = list(self._dq)
            self._dq.clear()
            return items

    def __len__(self) -> int:
        with self._cond:
            return len(self._dq)


class Bus:
    """Typed pub/sub for one vehicle on one session. Topics are names like ``uwb/measurement``."""

    def __init__(self, session: zenoh.Session, vehicle: str, fmt: Format = "json", log: logging.Logger | None = None) -> None:
        self.session = session
        self.keys = VehicleKeys(vehicle)
        self.vehicle = vehicle
        self.fmt: Format = fmt
        self.log = log or get_logger("bus")
        self.warn = RateLimitedLog(self.log)
        self.stats = BusStats()
        self._subs: list = []
        self._pubs: list[Publisher] = []

    # --- keys -------------------------------------------------------------------------------------------
    def key(self, topic_or_key: str) -> str:
        """A topic of this vehicle (``vehicle/state``) or a full key / key expression (``uwbf/...``)."""
        if topic_or_key.startswith("uwbf/"):
            return topic_or_key
        return self.keys.topic(topic_or_key)

    # --- publishing -------------------------------------------------------------------------------------
    def publisher(self, topic_or_key: str, msg_type: type[M] | None = None, *, block: bool | None = None) -> Publisher[M]:
        """A publisher on a topic of this vehicle or a full key; the type defaults to the key's
        (schemas.keys). ``block=None``: the key's default (``blocks_by_default``); ``True``: never drop
        under congestion, the caller waits instead (the simulated world, whose time is its own to hold back);
        ``False``: drop."""
        key = self.key(topic_or_key)
        t = msg_type if msg_type is not None else type_for_key(key)
        if t is None:
            raise KeyError(f"no message type for {key!r}")
        pub = Publisher(self, key, t, blocks_by_default(key) if block is None else block)
        self._pubs.append(pub)
        return pub

    # --- subscribing ------------------------------------------------------------------------------------
    def subscribe(self, topic_or_key: str, callback: Callable[[Received], None], msg_type: type[M] | None = None) -> None:
        """Calls ``callback(Received)`` for every valid sample (on a Zenoh thread). Invalid samples are counted."""
        keyexpr = self.key(topic_or_key)
        concrete = "*" not in keyexpr
        # the type each key carries, looked up once per key (a wildcard subscription sees several)
        types: dict[str, type[Message] | None] = {keyexpr: msg_type or type_for_key(keyexpr)} if concrete else {}
        # the last encoding seen and its text: comparing Zenoh's Encoding objects is cheaper than formatting one
        last_encoding: list = [None]  # (Encoding, its text), replaced as one tuple (callbacks may run on several threads)

        def on_sample(sample: zenoh.Sample) -> None:
            payload = sample.payload
            size = len(payload)
            if size == 0 and sample.kind != _PUT:  # a DELETE has no payload: the kind is read only then
                return
            key = keyexpr if concrete else str(sample.key_expr)
            if size > MAX_SAMPLE_BYTES:  # before any copy or decode: a flood of huge samples costs nothing here
                self.stats.oversize[key] += 1
                self.warn.warn(f"oversize:{key}", "dropped a %d-byte sample on %s (over %d bytes; %d so far)",
                               size, key, MAX_SAMPLE_BYTES, self.stats.oversize[key])
                return
            encoding = sample.encoding
            seen = last_encoding[0]
            if seen is None or encoding != seen[0]:
                seen = last_encoding[0] = (encoding, str(encoding))
            expected = types.get(key, _UNKNOWN)
            if expected is _UNKNOWN:
                expected = msg_type or type_for_key(key)
                if len(types) < _MAX_TYPED_KEYS:  # bounded: a flood of made-up keys cannot grow it
                    types[key] = expected
            try:
                # the key only when no type is known from it: decode then names the key in its error
                msg = decode(payload.to_bytes(), seen[1], key=None if expected is not None else key, expected=expected)
            except DecodeError as exc:
                self.stats.invalid[key] += 1
                self.stats.last_error = f"{key}: {exc}"
                self.warn.warn(f"invalid:{key}", "dropped an invalid sample on %s: %s (%d so far)", key, exc, self.stats.invalid[key])
                return
            self.stats.received[key] += 1
            try:
                callback(Received(msg, key, time.monotonic()))
            except Exception:  # a bug in a handler must not kill the subscriber thread silently
                self.log.exception("handler for %s failed", key)

        self._subs.append(self.session.declare_subscriber(keyexpr, on_sample))

    def latest(self, topic_or_key: str, msg_type: type[M] | None = None) -> Latest[M]:
        holder: Latest[M] = Latest()
        self.subscribe(topic_or_key, holder._set, msg_type)
        return holder

    def queue(self, topic_or_key: str, msg_type: type[M] | None = None, maxlen: int = 1000) -> Queue[M]:
        q: Queue[M] = Queue(maxlen)
        self.subscribe(topic_or_key, q._put, msg_type)
        return q

    def close(self) -> None:
        """Undeclares every subscriber and publisher of this bus (the session stays open)."""
        handles = [*self._subs, *(p._pub for p in self._pubs)]
        self._subs.clear()
        self._pubs.clear()
        for h in handles:
            undeclare_quietly(h)
