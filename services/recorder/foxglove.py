"""Channel schemas in the JSON Schema subset Foxglove reads, and a check of that subset (pure: dicts in, dicts out).

What Foxglove documents and does:

- Foxglove's "Custom schema encodings" page (docs.foxglove.dev/docs/getting-started/custom/custom-schema-encodings):
  JSON data uses schema encoding ``jsonschema`` and message encoding ``json``; the schema "must be a JSON Schema
  definition with "type": "object""; each message is UTF-8 JSON representing an object; binary data is a base64
  string with ``"contentEncoding": "base64"``; internal ``$ref`` (``#/$defs/Name``, ``#/definitions/Name``) is
  supported, external references are not.
- The parser behind it, ``parseJsonSchema`` (foxglove/studio, packages/mcap-support/src/parseJsonSchema.ts, the
  last open-source version; the Lichtblick fork keeps it): the root must have ``type: "object"`` (else
  ``Expected "type": "object"``); every property is mapped by its own ``type`` alone: boolean -> bool, string ->
  string (``contentEncoding`` only ``base64`` -> uint8[]), number / integer -> a number, object -> a nested type
  (read from its ``properties``), array -> by ``items.type`` (boolean, string, number, integer, object; no arrays
  of arrays). Anything else throws ``Unsupported type ...`` and the whole channel is refused: ``type: "null"``, a
  missing ``type`` (so ``anyOf`` nullables, ``enum``-only fields and bare ``$ref`` fields), and tuples
  (``prefixItems`` with ``items: false``). ``oneOf`` is read only as an enumeration of numeric ``const`` values. A
  type list such as ``["number", "null"]`` is refused by foxglove/studio and accepted by Lichtblick only, so it is
  not used here. Unknown keywords (``minimum``, ``enum``, ``default`` ...) are ignored.

So the recorder writes, per message, the msgspec JSON Schema (``schemas.export``) rewritten into that subset:
the root is the message's own object schema (``type``, ``properties``, ``required``); a nullable field carries
its value's type, with the null said in its description; an enumeration is a ``string`` with its ``enum``; a
fixed-length tuple is an array of its item type with ``minItems``/``maxItems``; a nested message type is
inlined (no ``$ref``: both the documented and the open-source parser read it). Validation of our own decoding
does not change: the codec still validates every sample with msgspec, never with these schemas.
"""

from __future__ import annotations

import json
from typing import Any

SUBSET = (
    "root `type: object` with `properties` (and `required`)",
    "every property one `type` of boolean, string, number, integer, object, array (no anyOf/allOf/not, no type lists, "
    "no `null`); `oneOf` only as numeric `const` values",
    "strings: `contentEncoding` only `base64` (binary)",
    "arrays: `items` one schema of type boolean, string, number, integer or object (no tuples, no arrays of arrays)",
    "nested objects with their own `properties`",
    "`$ref` only internal (`#/$defs/Name`, `#/definitions/Name`) and resolvable",
)

FIELD_TYPES = ("boolean", "string", "number", "integer", "object", "array")
ITEM_TYPES = ("boolean", "string", "number", "integer", "object")
_NULL = {"type": "null"}
_ANNOTATIONS = ("title", "description", "default", "examples")
_NOT_READ = ("anyOf", "allOf", "not", "if", "then", "else")


# --- the transform -------------------------------------------------------------------------------------------


def foxglove_schema(schema: dict) -> dict:
    """The Foxglove-readable form of one msgspec message schema (``{"$ref": "#/$defs/X", "$defs": {...}}``).

    Best effort and total: a shape it cannot map is left as it is, for ``foxglove_problems`` to name.
    """
    defs = dict(schema.get("$defs", {}))
    defs.update(schema.get("definitions", {}))
    root = _deref(schema, defs)
    root_name = _ref_name(schema["$ref"]) if isinstance(schema.get("$ref"), str) else None
    out_defs: dict[str, dict] = {}
    out = _object(root, defs, (root_name,) if root_name else (), out_defs)
    out["$comment"] = "written by uwb-follow's recorder from the msgspec schema; samples are validated by msgspec, not by this schema"
    if out_defs:  # only a recursive type needs them
        out["$defs"] = out_defs
    return out


def _deref(node: dict, defs: dict) -> dict:
    ref = node.get("$ref")
    if isinstance(ref, str):
        name = _ref_name(ref)
        if name is not None and name in defs:
            return {**defs[name], **{k: v for k, v in node.items() if k in _ANNOTATIONS}}
    return node


def _ref_name(ref: str) -> str | None:
    for prefix in ("#/$defs/", "#/definitions/"):
        if ref.startswith(prefix) and "/" not in ref[len(prefix):]:
            return ref[len(prefix):]
    return None


def _object(body: dict, defs: dict, seen: tuple[str, ...], out_defs: dict) -> dict:
    if body.get("type") != "object" or not isinstance(body.get("properties"), dict):
        return dict(body)
    out: dict[str, Any] = {k: body[k] for k in ("title", "description") if k in body}
    out["type"] = "object"
    out["properties"] = {name: _field(spec, defs, seen, out_defs) for name, spec in body["properties"].items()}
    out["required"] = list(body.get("required", []))
    return out


def _field(spec: Any, defs: dict, seen: tuple[str, ...], out_defs: dict) -> Any:
    if not isinstance(spec, dict):
        return spec
    notes = {k: spec[k] for k in _ANNOTATIONS if k in spec}
    ref = spec.get("$ref")
    if isinstance(ref, str):
        name = _ref_name(ref)
        if name is None or name not in defs:
            return dict(spec)
        if name in seen:  # a recursive type: keep the reference, define it once at the root
            if name not in out_defs:
                out_defs[name] = {}
                out_defs[name] = _object(defs[name], defs, seen, out_defs)
            return {"$ref": f"#/$defs/{name}", **notes}
        return {**_field(defs[name], defs, seen + (name,), out_defs), **notes}
    alternatives = spec.get("anyOf")
    if isinstance(alternatives, list):
        values = [a for a in alternatives if a != _NULL]
        if len(values) != 1:
            return dict(spec)
        inner = _field(values[0], defs, seen, out_defs)
        if not isinstance(inner, dict):
            return dict(spec)
        rest = {k: v for k, v in spec.items() if k != "anyOf"}
        out = {**inner, **rest}  # msgspec puts the description in the non-null alternative
        if len(values) < len(alternatives):
            out = _nullable(out)
        return out
    kind = spec.get("type")
    if isinstance(kind, list):
        kinds = [k for k in kind if k != "null"]
        if len(kinds) != 1:
            return dict(spec)
        out = _field({**spec, "type": kinds[0]}, defs, seen, out_defs)
        return _nullable(out) if len(kinds) < len(kind) else out
    out = dict(spec)
    if kind is None:
        values = out.get("enum", [out["const"]] if "const" in out else None)
        inferred = _type_of_values(values) if isinstance(values, list) else None
        if inferred is None:
            return out
        out = {"type": inferred, **out}
        kind = inferred
    if kind == "object":
        return {**_object(out, defs, seen, out_defs), **notes}
    if kind == "array":
        prefix = out.pop("prefixItems", None)
        if isinstance(prefix, list) and prefix:
            items = [_field(p, defs, seen, out_defs) for p in prefix]
            if all(i == items[0] for i in items):
                out["items"] = items[0]
                out.setdefault("minItems", len(items))
                out.setdefault("maxItems", len(items))
            else:
                out["prefixItems"] = prefix
        elif isinstance(out.get("items"), dict):
            out["items"] = _field(out["items"], defs, seen, out_defs)
    return out


def _type_of_values(values: list) -> str | None:
    if not values:
        return None
    if all(isinstance(v, str) for v in values):
        return "string"
    if all(isinstance(v, bool) for v in values):
        return "boolean"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "integer"
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return "number"
    return None


def _nullable(out: dict) -> dict:
    """The value's own type; the null said in the description (Foxglove shows a null value as null)."""
    out = dict(out)
    if out.get("default", 0) is None:
        del out["default"]
    text = str(out.get("description", ""))
    if "null" not in text.lower():
        out["description"] = f"{text}; null: not set" if text else "null: not set"
    return out


# --- the check -----------------------------------------------------------------------------------------------


def foxglove_problems(schema: Any) -> list[str]:
    """What in one channel schema Foxglove's JSON Schema support does not read (see SUBSET); [] if nothing."""
    if not isinstance(schema, dict):
        return ["the schema is not a JSON object"]
    problems: list[str] = []
    if "$ref" in schema:
        problems.append("root: a `$ref`, not an object schema (Foxglove wants `type: object` at the root)")
    _check_object(schema, schema, "root", (), problems)
    return problems


def schema_record_problems(encoding: str, data: bytes) -> list[str]:
    """The check of one MCAP schema record: encoding ``jsonschema`` and a schema in the subset."""
    if encoding != "jsonschema":
        return [f"schema encoding {encoding!r}, not 'jsonschema'"]
    try:
        schema = json.loads(bytes(data).decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        return [f"schema data is not JSON: {exc}"]
    return foxglove_problems(schema)


def message_problems(schema: dict, message: Any) -> list[str]:
    """What in one JSON message Foxglove would not show as the schema says: not an object, a field the schema
    does not name (no Plot path), a value of another type than its field's (null is fine: 'not set')."""
    if not isinstance(message, dict):
        return ["the message is not a JSON object"]
    props = schema.get("properties", {})
    problems = []
    for name, value in message.items():
        spec = props.get(name)
        if spec is None:
            problems.append(f"{name}: not in the schema")
        elif value is not None and not _value_fits(spec.get("type"), value):
            problems.append(f"{name}: {type(value).__name__} value for a {spec.get('type')} field")
    return problems


def _value_fits(kind: Any, value: Any) -> bool:
    python = {"boolean": bool, "string": str, "object": dict, "array": list}
    if kind in ("number", "integer"):
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return kind in python and isinstance(value, python[kind])


def _resolve(ref: Any, root: dict, path: str, problems: list[str]) -> tuple[str | None, dict | None]:
    if not isinstance(ref, str) or _ref_name(ref) is None:
        problems.append(f"{path}: `$ref` {ref!r} is not internal (#/$defs/Name or #/definitions/Name)")
        return None, None
    name = _ref_name(ref)
    table = root.get("$defs" if ref.startswith("#/$defs/") else "definitions", {})
    target = table.get(name) if isinstance(table, dict) else None
    if not isinstance(target, dict):
        problems.append(f"{path}: `$ref` {ref} does not resolve")
        return None, None
    return ref, target


def _check_object(node: dict, root: dict, path: str, seen: tuple[str, ...], problems: list[str]) -> None:
    if node.get("type") != "object":
        problems.append(f"{path}: `type` {node.get('type')!r}, not 'object'")
        return
    props = node.get("properties")
    if not isinstance(props, dict):
        problems.append(f"{path}: an object without `properties` (Foxglove reads an object's fields from them)")
        return
    required = node.get("required", [])
    if not isinstance(required, list) or any(r not in props for r in required):
        problems.append(f"{path}: `required` names fields that are not in `properties`")
    for name, spec in props.items():
        _check_field(spec, root, f"{path}.{name}", seen, problems, item=False)


def _check_field(spec: Any, root: dict, path: str, seen: tuple[str, ...], problems: list[str], item: bool) -> None:
    if not isinstance(spec, dict):
        problems.append(f"{path}: {json.dumps(spec)} is not a schema object")
        return
    if "$ref" in spec:
        ref, target = _resolve(spec["$ref"], root, path, problems)
        if target is not None and ref not in seen:
            _check_field(target, root, path, seen + (ref,), problems, item)
        return
    for keyword in _NOT_READ:
        if keyword in spec:
            problems.append(f"{path}: `{keyword}` (Foxglove maps a field by its own `type` only)")
            return
    if "oneOf" in spec and not item:
        alternatives = spec["oneOf"]
        if not (isinstance(alternatives, list) and alternatives and all(
                isinstance(a, dict) and isinstance(a.get("const"), (int, float)) and not isinstance(a.get("const"), bool)
                for a in alternatives)):
            problems.append(f"{path}: `oneOf` other than numeric `const` values")
        return
    kind = spec.get("type")
    allowed = ITEM_TYPES if item else FIELD_TYPES
    if kind is None:
        problems.append(f"{path}: no `type`")
        return
    if isinstance(kind, list):
        problems.append(f"{path}: `type` list {kind} (Foxglove's parser wants one type)")
        return
    if kind not in allowed:
        what = "array item type" if item else "type"
        problems.append(f"{path}: unsupported {what} {kind!r}")
        return
    if kind == "string":
        encoding = spec.get("contentEncoding")
        if encoding is not None and (item or encoding != "base64"):
            problems.append(f"{path}: `contentEncoding` {encoding!r} (only base64, and not in arrays)")
    elif kind == "object":
        _check_object(spec, root, path, seen, problems)
    elif kind == "array":
        items = spec.get("items")
        if not isinstance(items, dict):
            problems.append(f"{path}: array without one `items` schema (a tuple: `prefixItems`/`items: false`)")
            return
        _check_field(items, root, f"{path}[]", seen, problems, item=True)
