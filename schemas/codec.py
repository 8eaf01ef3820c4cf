"""Encoding and decoding of samples, with the Zenoh encoding string that names format, type and version.

Encoding strings look like ``application/json;uwbf.UwbMeasurement/1`` (or ``application/msgpack;...``).
Decoding dispatches on that string; where a sample carries no schema (a tool such as z_pub published it),
the type is taken from the key. Every decode validates: a malformed or invalid sample raises DecodeError.
"""

from __future__ import annotations

import functools
from typing import Literal

import msgspec

from schemas import ALL_MESSAGES
from schemas.base import Message
from schemas.keys import type_for_key

Format = Literal["json", "msgpack"]
MIME: dict[str, str] = {"json": "application/json", "msgpack": "application/msgpack"}
_FORMAT_OF_MIME = {v: k for k, v in MIME.items()}
_TYPES_BY_NAME: dict[str, type[Message]] = {f"uwbf.{m.TYPE_NAME}": m for m in ALL_MESSAGES}

_JSON_ENCODER = msgspec.json.Encoder()
_MSGPACK_ENCODER = msgspec.msgpack.Encoder()
_json_decoders: dict[type, msgspec.json.Decoder] = {}
_msgpack_decoders: dict[type, msgspec.msgpack.Decoder] = {}


class DecodeError(ValueError):
    """A sample that cannot be decoded into a valid message (malformed, wrong type, invalid value)."""


def encoding_for(msg_type: type[Message], fmt: Format = "json") -> str:
    """The Zenoh encoding string for a message type in a format."""
    if fmt not in MIME:
        raise ValueError(f"unknown format {fmt!r}: use json or msgpack")
    return f"{MIME[fmt]};{msg_type.schema_id()}"


def encode(msg: Message, fmt: Format = "json") -> bytes:
    """Encodes a message after checking it (no NaN, consistent fields); raises ValueError if invalid."""
    msg.validate()
    if fmt == "json":
        return _JSON_ENCODER.encode(msg)
    if fmt == "msgpack":
        return _MSGPACK_ENCODER.encode(msg)
    raise ValueError(f"unknown format {fmt!r}: use json or msgpack")


@functools.lru_cache(maxsize=256)  # a bus sees a handful of encodings; bounded against made-up ones
def parse_encoding(encoding: str | None) -> tuple[Format | None, type[Message] | None, int | None]:
    """(format, message type, version) named by an encoding string; unknown parts are None."""
    if not encoding:
        return None, None, None
    mime, _, schema = str(encoding).partition(";")
    fmt = _FORMAT_OF_MIME.get(mime.strip())
    if fmt is None and mime.strip() in ("text/json", "text/plain", "zenoh/bytes", "zenoh/string"):
        fmt = "json"
    msg_type = None
    version = None
    if schema:
        name, _, ver = schema.strip().partition("/")
        msg_type = _TYPES_BY_NAME.get(name)
        if msg_type is None:
            raise DecodeError(f"unknown message type {name!r} in encoding {encoding!r}")
        try:
            version = int(ver) if ver else None
        except ValueError as exc:
            raise DecodeError(f"bad schema version in encoding {encoding!r}") from exc
    return fmt, msg_type, version


def decode(payload: bytes, encoding: str | None = None, key: str | None = None, expected: type[Message] | None = None) -> Message:
    """Decodes and validates one sample.

    The type comes from the encoding, else from ``expected``, else from the key. A type named by the encoding
    that differs from ``expected`` is an error (a sample of the wrong type on a key).
    """
    fmt, msg_type, version = parse_encoding(encoding)
    key_type = type_for_key(key) if key is not None else None
    want = expected or key_type
    if msg_type is None:
        msg_type = want
    elif want is not None and msg_type is not want:
        raise DecodeError(f"sample of type {msg_type.TYPE_NAME} where {want.TYPE_NAME} is expected")
    if msg_type is None:
        raise DecodeError(f"cannot tell the message type of a sample on {key!r} (encoding {encoding!r})")
    if version is not None and version != msg_type.VERSION:
        raise DecodeError(f"{msg_type.TYPE_NAME} version {version} is not supported (this build speaks {msg_type.VERSION})")
    if fmt is None:
        # no usable mime: JSON text starts with '{' after optional white space
        fmt = "json" if bytes(payload[:64]).lstrip()[:1] == b"{" else "msgpack"
    try:
        if fmt == "json":
            dec = _json_decoders.get(msg_type)
            if dec is None:
                dec = _json_decoders[msg_type] = msgspec.json.Decoder(msg_type)
        else:
            dec = _msgpack_decoders.get(msg_type)
            if dec is None:
                dec = _msgpack_decoders[msg_type] = msgspec.msgpack.Decoder(msg_type)
        msg = dec.decode(payload)
        msg.validate()
    except (msgspec.DecodeError, ValueError, TypeError) as exc:
        raise DecodeError(f"invalid {msg_type.TYPE_NAME}: {exc}") from exc
    return msg


def from_builtins(msg_type: type[Message], obj: object) -> Message:
    """Builds and validates a message from plain Python objects (e.g. parsed JSON); raises DecodeError."""
    try:
        msg = msgspec.convert(obj, msg_type)
        msg.validate()
    except (msgspec.ValidationError, ValueError, TypeError) as exc:
        raise DecodeError(f"invalid {msg_type.TYPE_NAME}: {exc}") from exc
    return msg


def to_builtins(msg: Message) -> dict:
    """The message as a plain dict (for printing as JSON)."""
    return msgspec.to_builtins(msg)
