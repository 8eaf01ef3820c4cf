"""Settings: defaults in code < TOML file < environment < command-line flags, validated at start.

A service declares its settings as a msgspec Struct deriving from CommonSettings. Every field becomes a
flag ``--field-name``, an environment variable ``UWBF_FIELD_NAME`` and a TOML key (top level, or in the
table named after the service, which wins). A bad value stops the service with a message naming the
setting and exit status 2.
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import re
import sys
import tomllib
from typing import Annotated, Any, Literal, Sequence

import msgspec

from schemas.keys import DEFAULT_VEHICLE, validate_name

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
# Zenoh's endpoint form <protocol>/<address>[?<metadata>][#<config>] (checked offline: a typo must not retry forever)
_ENDPOINT = re.compile(r"^[A-Za-z][A-Za-z0-9+_-]*/\S+$")


class SettingsError(Exception):
    """A setting that is missing, malformed or out of range; the message names the setting."""


class FieldValueError(ValueError):
    """A bad value of one field, raised by a settings (or config) Struct's ``__post_init__``:
    ``raise FieldValueError("aoa_sign", "must be +1 or -1")``. msgspec turns it into its ValidationError with this
    as the cause; ``field_error`` reads the field back from it."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field
        self.message = message


def field_error(exc: Exception) -> tuple[str | None, str]:
    """(the field, the message) of a failed msgspec conversion: a FieldValueError's own, else the top-level field of
    msgspec's "... - at `$.field[0]`"; (None, the text) when the error names no field."""
    cause = exc.__cause__ if isinstance(exc.__cause__, FieldValueError) else exc
    if isinstance(cause, FieldValueError):
        return cause.field, cause.message
    text = str(exc)
    if " - at `$." in text:
        msg, _, where = text.rpartition(" - at `$.")
        return re.split(r"[.\[`]", where, maxsplit=1)[0], msg
    return None, text


class CommonSettings(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """Settings every service and tool has."""

    vehicle: Annotated[str, msgspec.Meta(description="vehicle name, the key chunk uwbf/<vehicle>/")] = DEFAULT_VEHICLE
    connect: Annotated[list[str], msgspec.Meta(description="Zenoh endpoint(s) to connect to (default tcp/127.0.0.1:7447)")] = []
    listen: Annotated[list[str], msgspec.Meta(description="Zenoh endpoint(s) to listen on (router mode, or peers)")] = []
    zenoh_config: Annotated[str | None, msgspec.Meta(description="Zenoh JSON5 config file (else ZENOH_CONFIG, else the embedded default)")] = None
    mode: Annotated[Literal["client", "peer", "router"], msgspec.Meta(description="Zenoh session mode")] = "client"
    encoding: Annotated[Literal["json", "msgpack"], msgspec.Meta(description="wire format of published samples")] = "json"
    clock: Annotated[Literal["wall", "sim"], msgspec.Meta(description="time base: UTC wall clock, or uwbf/@sim/clock")] = "wall"
    log_level: Annotated[Literal["debug", "info", "warning", "error"], msgspec.Meta(description="log level on stderr")] = "info"
    json: Annotated[bool, msgspec.Meta(description="machine-readable output on stdout")] = False
    settings: Annotated[str | None, msgspec.Meta(description="TOML settings file (also UWBF_SETTINGS)")] = None

    def __post_init__(self) -> None:
        try:
            validate_name(self.vehicle)
        except ValueError as exc:
            raise FieldValueError("vehicle", str(exc)) from None
        for name in ("connect", "listen"):
            for ep in getattr(self, name):
                if not _ENDPOINT.match(ep):
                    raise FieldValueError(name, f"{ep!r} is not a Zenoh endpoint (PROTOCOL/ADDRESS, e.g. tcp/127.0.0.1:7447)")


def read_toml(path: str | os.PathLike, what: str) -> dict:
    """The document of a TOML file; ValueError "cannot read <what>: <why>" or "<what> is not valid TOML: ..."."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ValueError(f"cannot read {what}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{what} is not valid TOML: {exc}") from None


def _field_infos(cls: type) -> list[msgspec.inspect.Field]:
    info = msgspec.inspect.type_info(cls)
    return list(info.fields)


def _field_types(cls: type) -> dict[str, msgspec.inspect.Type]:
    """name -> the type of each field, without its Meta (description, bounds)."""
    return {f.name: f.type.type if isinstance(f.type, msgspec.inspect.Metadata) else f.type for f in _field_infos(cls)}


def _is_bool(t: msgspec.inspect.Type) -> bool:
    return isinstance(t, msgspec.inspect.BoolType)


def _is_list(t: msgspec.inspect.Type) -> bool:
    return isinstance(t, (msgspec.inspect.ListType, msgspec.inspect.TupleType, msgspec.inspect.VarTupleType))


def _wants_str(t: msgspec.inspect.Type) -> bool:
    """A str field, or a Literal of strings (e.g. firmware "1.0" | "1.1": never parse its value as a number)."""
    return isinstance(t, msgspec.inspect.StrType) or (
        isinstance(t, msgspec.inspect.LiteralType) and all(isinstance(v, str) for v in t.values)
    )


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _parse_scalar(text: str) -> Any:
    """An env/flag value: JSON if it parses (numbers, true/false, lists), else the plain string."""
    try:
        return json.loads(text)
    except (ValueError, TypeError):
        return text


def add_settings_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """Adds one flag per settings field (dest ``_s_<name>``), so callers can add their own arguments too."""
    group = parser.add_argument_group("settings")
    for f in _field_infos(cls):
        t = f.type
        desc = ""
        if isinstance(t, msgspec.inspect.Metadata):
            desc = (t.extra_json_schema or {}).get("description", "") or ""
            t = t.type
        helptext = desc or f"the {f.name.replace('_', ' ')} setting (UWBF_{f.name.upper()})"
        choices = _choices(cls, f.name)
        if choices:
            helptext += f"; one of {', '.join(choices)}"
        if f.default is not msgspec.NODEFAULT and f.default not in (None, [], ()):
            helptext = f"{desc} (default {f.default})" if desc else f"default {f.default}"
        dest = "_s_" + f.name
        if _is_bool(t):
            group.add_argument(_flag(f.name), dest=dest, action=argparse.BooleanOptionalAction, default=None, help=helptext)
        elif _is_list(t):
            group.add_argument(_flag(f.name), dest=dest, action="append", default=None, metavar="VALUE", help=helptext + " (repeatable)")
        else:
            group.add_argument(_flag(f.name), dest=dest, default=None, metavar=f.name.upper(), help=helptext)


_KIND_WORDS = {msgspec.inspect.FloatType: "a number", msgspec.inspect.IntType: "a whole number", msgspec.inspect.StrType: "a text"}


def _choices(cls: type | None, name: str) -> list[str] | None:
    """What a setting with Literal values takes: its values, and the other kinds a union admits ("a number" for
    ``float | Literal["all"]``); None if ``name`` has no Literal values."""
    if cls is None:
        return None
    t = _field_types(cls).get(name)
    others: list[str] = []
    if isinstance(t, msgspec.inspect.UnionType):  # Literal[...] | None, or float | Literal["all"]
        lit = next((u for u in t.types if isinstance(u, msgspec.inspect.LiteralType)), None)
        others = [_KIND_WORDS[type(u)] for u in t.types if type(u) in _KIND_WORDS]
        t = lit if lit is not None else t
    if isinstance(t, msgspec.inspect.LiteralType):
        return others + [str(v) for v in t.values]
    return None


def _describe(exc: Exception, cls: type | None = None) -> str:
    field, msg = field_error(exc)
    if field is not None:  # name the setting first
        choices = _choices(cls, field)
        if choices and msg.startswith("Invalid enum value"):
            msg += f": choose one of {', '.join(choices)}"
        return f"setting `{field}` ({_flag(field)} / UWBF_{field.upper()}): {msg}"
    if "Object contains unknown field" in msg:
        return f"unknown setting: {msg}"
    return msg


def _closest(word: str, choices) -> str:
    """ "; did you mean 'x'?" for the nearest valid name, or "; valid: a, b, ..." when none is near."""
    choices = sorted(set(choices))
    near = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    if near:
        return f"; did you mean {near[0]!r}?"
    return f"; valid: {', '.join(choices)}" if len(choices) <= 30 else ""


def check_settings_file(doc: dict, path: str, names: list[str], service: str = "") -> None:
    """A settings file shared by every service: each table must be named after a service or tool of `uwbf`,
    each top-level key a setting every service has (or one of this service's). SettingsError naming the
    closest valid name otherwise: a typo is never silently ignored."""
    from services.commands import COMMANDS

    common = set(CommonSettings.__struct_fields__)
    tables = set(COMMANDS.names()) | {service}
    for key, value in doc.items():
        if isinstance(value, dict):
            if key not in tables:
                raise SettingsError(f"setting `settings`: unknown table [{key}] in {path}{_closest(key, tables)}")
        elif key not in common and key not in names:
            raise SettingsError(f"setting `settings`: unknown top-level setting {key!r} in {path}{_closest(key, common | set(names))}"
                                " (a service's own settings go in its [service] table)")


def resolve_settings(cls: type, service: str, namespace: argparse.Namespace | None, environ: dict[str, str] | None = None):
    """Layers defaults < TOML < environment < flags into an instance of ``cls``; raises SettingsError."""
    environ = dict(os.environ if environ is None else environ)
    types = _field_types(cls)
    names = list(types)
    flags: dict[str, Any] = {}
    if namespace is not None:
        for n in names:
            v = getattr(namespace, "_s_" + n, None)
            if v is not None:
                flags[n] = v
    env: dict[str, Any] = {}
    for n in names:
        key = "UWBF_" + n.upper()
        if key in environ and environ[key] != "":
            raw = environ[key]
            value = _parse_scalar(raw)
            ftype = types[n]
            if _is_list(ftype) and not isinstance(value, list):
                value = [s for s in raw.split(",") if s]
            env[n] = value
    toml_path = flags.get("settings") or env.get("settings")
    toml_values: dict[str, Any] = {}
    if toml_path:
        try:
            doc = read_toml(toml_path, toml_path)
        except ValueError as exc:
            raise SettingsError(f"setting `settings`: {exc}") from None
        check_settings_file(doc, toml_path, names, service)
        section = doc.get(service, {})
        toml_values = {k: v for k, v in doc.items() if not isinstance(v, dict) and k in names}
        if isinstance(section, dict):
            unknown = [k for k in section if k not in names]
            if unknown:
                raise SettingsError(f"unknown setting {unknown[0]!r} in [{service}] of {toml_path}{_closest(unknown[0], names)}")
            toml_values.update(section)
    merged: dict[str, Any] = {}
    merged.update(toml_values)
    merged.update(env)
    for n, v in flags.items():
        ftype = types[n]
        if _is_list(ftype):
            merged[n] = [item for raw in v for item in str(raw).split(",") if item]
        elif isinstance(v, str):
            merged[n] = v if _wants_str(ftype) else _parse_scalar(v)
        else:
            merged[n] = v
    for n, v in list(merged.items()):
        ftype = types[n]
        if _wants_str(ftype) and not isinstance(v, (str, list, dict)):
            merged[n] = str(v)
    try:
        return msgspec.convert(merged, cls, strict=False)
    except (msgspec.ValidationError, ValueError, TypeError) as exc:
        raise SettingsError(_describe(exc, cls)) from None


def load_settings(cls: type, service: str, argv: Sequence[str] | None = None, parser: argparse.ArgumentParser | None = None):
    """Parses ``argv`` (flags of every field of ``cls``) and returns (settings, namespace).

    On a bad setting prints the message naming it and exits with status 2.
    """
    if parser is None:
        parser = argparse.ArgumentParser(prog=f"uwbf {service}", description=(cls.__doc__ or "").strip().split("\n")[0] or None)
    add_settings_arguments(parser, cls)
    namespace = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        settings = resolve_settings(cls, service, namespace)
    except SettingsError as exc:
        print(f"uwbf {service}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    return settings, namespace
