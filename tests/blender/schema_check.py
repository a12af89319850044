"""A small validator for the JSON-schema subset the report schemas use: ``type`` (one or a
list; "integer" excludes bools and floats), ``enum``, ``properties``, ``required``,
``additionalProperties: False``, ``items``, ``minimum`` and ``anyOf``."""

from __future__ import annotations

_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
    "null": lambda v: v is None,
}
_KNOWN = {"type", "enum", "properties", "required", "additionalProperties", "items",
          "minimum", "anyOf"}


def errors(value, schema, where="$") -> list[str]:
    """Every way ``value`` breaks ``schema`` (empty: it conforms)."""
    unknown = set(schema) - _KNOWN
    if unknown:
        raise ValueError(f"{where}: schema keyword(s) {sorted(unknown)} not supported")
    if "anyOf" in schema:
        if all(errors(value, sub, where) for sub in schema["anyOf"]):
            return [f"{where}: matches none of anyOf"]
        return []
    out = []
    if "type" in schema:
        types = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        if not any(_TYPES[t](value) for t in types):
            return [f"{where}: {value!r} is not of type {types}"]
    if "enum" in schema and not any(value == e and type(value) is type(e)
                                    for e in schema["enum"]):
        out.append(f"{where}: {value!r} not in {schema['enum']}")
    if "minimum" in schema and _TYPES["number"](value) and value < schema["minimum"]:
        out.append(f"{where}: {value!r} below {schema['minimum']}")
    if isinstance(value, dict):
        props = schema.get("properties", {})
        for name in schema.get("required", ()):
            if name not in value:
                out.append(f"{where}: {name!r} missing")
        for name, v in value.items():
            if name in props:
                out.extend(errors(v, props[name], f"{where}.{name}"))
            elif schema.get("additionalProperties", True) is False:
                out.append(f"{where}: unexpected {name!r}")
    if isinstance(value, list) and "items" in schema:
        for i, v in enumerate(value):
            out.extend(errors(v, schema["items"], f"{where}[{i}]"))
    return out


def assert_valid(value, schema):
    problems = errors(value, schema)
    assert not problems, "\n".join(problems[:20])
