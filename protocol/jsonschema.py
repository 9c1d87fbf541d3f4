"""JSON schemas of the wire messages, generated from the field specs.

Used for the ``jsonschema`` schema records of MCAP recordings (``PROTOCOL.md``),
so Foxglove and other tools know each field's type, range and unit.
"""

from __future__ import annotations

from typing import Any

from khepera.protocol.errors import ProtocolError
from khepera.protocol.fields import json_type, specs
from khepera.protocol.messages import BY_SCHEMA


def json_schema(cls: type) -> dict[str, Any]:
    """The JSON schema (draft 2020-12 subset) of a message class."""
    fields = specs(cls)
    return {
        "type": "object",
        "title": getattr(cls, "SCHEMA", cls.__name__),
        "description": getattr(cls, "DOC", "") or (cls.__doc__ or "").strip(),
        "properties": {name: json_type(s) for name, s in fields},
        "required": [name for name, s in fields if s.required],
    }


def schema_for(schema_name: str) -> dict[str, Any]:
    """The JSON schema of a schema name such as ``khepera.Proximity/1``."""
    try:
        return json_schema(BY_SCHEMA[schema_name])
    except KeyError:
        raise ProtocolError(f"unknown schema {schema_name!r}; known: {sorted(BY_SCHEMA)}") from None
