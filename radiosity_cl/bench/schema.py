"""The benchmark's JSON format: a JSON Schema for documents and rows, and a validator.

Why: rows are compared across runs, machines and versions (``--compare``), so their shape is
a contract. :data:`ROW_SCHEMA` is standard JSON Schema (draft 2020-12 keywords only), so any
tool can check a file; :func:`validate` implements the subset used here without a new
dependency (the tests cross-check it against the ``jsonschema`` package where installed).

Bump :data:`FORMAT_VERSION` when a field changes meaning or is removed; adding an optional
field does not need a bump. Readers refuse other versions (:func:`validate_document`).
"""

from __future__ import annotations

from ..errors import RadiosityError

FORMAT_VERSION = 1

#: Phases every row times, in seconds. ``build`` (cold kernel builds, measured once per device,
#: scene and method in a warm-up run) is listed apart and NOT part of ``total``; ``total`` is the
#: wall time of the timed solve + render calls (queues finished), ``other`` what the listed phases
#: do not cover (host overhead).
PHASES = ("build", "load", "bvh", "meshing", "form_factors", "solve", "render", "other", "total")

KINDS = ("engine", "mitsuba")

_num = {"type": "number"}
_num0 = {"type": "number", "minimum": 0}
_opt_num0 = {"type": ["number", "null"], "minimum": 0}
_opt_int0 = {"type": ["integer", "null"], "minimum": 0}
_str = {"type": "string"}


def _obj(props: dict, required=None, extra=False) -> dict:
    return {
        "type": "object",
        "properties": props,
        "required": list(required if required is not None else props),
        "additionalProperties": extra,
    }


ROW_SCHEMA = _obj(
    {
        "format_version": {"type": "integer", "enum": [FORMAT_VERSION]},
        "project_version": _str,
        "kind": {"type": "string", "enum": list(KINDS)},
        "scene": _obj({"name": _str, "path": _str, "triangles": _opt_int0}, extra=True),
        "method": _str,
        "device": _obj(
            {
                "spec": _str,
                "name": _str,
                "platform": _str,
                "driver": _str,
                "compute_units": _opt_int0,
                "sub_devices": {"type": "integer", "minimum": 1},
            },
            extra=True,
        ),
        "params": _obj(
            {
                "width": {"type": "integer", "minimum": 1},
                "height": {"type": "integer", "minimum": 1},
                "spp": {"type": "integer", "minimum": 1},
                "shadow_rays": _opt_int0,
                "elements": _opt_int0,
                "rays_per_element": _opt_int0,
                "solver": {"type": ["string", "null"]},
                "seed": {"type": "integer"},
                "repeat": {"type": "integer", "minimum": 0},
                "defines": {"type": "object"},
            },
            extra=True,
        ),
        "seconds": _obj({p: _num0 for p in PHASES}),
        "rays": {"type": "integer", "minimum": 0},
        "rays_per_s": _opt_num0,
        "memory": _obj({"device_bytes_peak": _opt_int0, "source": _str}, extra=True),
        "error": _obj(
            {
                "relmse": _opt_num0,
                "mare": _opt_num0,
                "flip": _opt_num0,
                "nonfinite": _num0,
                "reference_floor": _opt_num0,
            }
        ),
        "reference": _obj(
            {"source": _str, "path": {"type": ["string", "null"]}, "spp": _opt_int0}, extra=True
        ),
        "elements_actual": _opt_int0,
        "engine_stats": {"type": "object"},
    }
)

DOCUMENT_SCHEMA = _obj(
    {
        "format_version": {"type": "integer", "enum": [FORMAT_VERSION]},
        "tool": _str,
        "project_version": _str,
        "created": _str,
        "machine": {"type": "object"},
        "config": {"type": "object"},
        "rows": {"type": "array", "items": ROW_SCHEMA},
        "failures": {
            "type": "array",
            "items": {"type": "object", "required": ["scene", "device", "what", "error"]},
        },
        "partial": {"type": "boolean"},
    },
    required=("format_version", "tool", "project_version", "created", "machine", "config", "rows"),
    extra=True,
)


class SchemaError(RadiosityError):
    """A benchmark JSON file or row does not match the format."""


_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
}


def errors(value, schema: dict, where: str = "$") -> list[str]:
    """Every violation of *schema* by *value* (the subset of JSON Schema used above)."""
    out = []
    types = schema.get("type")
    if types is not None:
        types = [types] if isinstance(types, str) else types
        if not any(_TYPES[t](value) for t in types):
            return [f"{where}: expected {' or '.join(types)}, got {type(value).__name__} {value!r:.60}"]
    if "enum" in schema and value not in schema["enum"]:
        out.append(f"{where}: {value!r} not one of {schema['enum']}")
    if "minimum" in schema and _TYPES["number"](value) and value < schema["minimum"]:
        out.append(f"{where}: {value!r} < minimum {schema['minimum']}")
    if isinstance(value, float) and value != value:
        out.append(f"{where}: NaN")
    if isinstance(value, dict):
        props = schema.get("properties", {})
        for key in schema.get("required", ()):
            if key not in value:
                out.append(f"{where}: missing {key!r}")
        for key, item in value.items():
            if key in props:
                out.extend(errors(item, props[key], f"{where}.{key}"))
            elif schema.get("additionalProperties", True) is False:
                out.append(f"{where}: unexpected field {key!r}")
    if isinstance(value, list) and "items" in schema:
        for i, item in enumerate(value):
            out.extend(errors(item, schema["items"], f"{where}[{i}]"))
    return out


def validate_row(row: dict) -> None:
    errs = errors(row, ROW_SCHEMA, "row")
    if errs:
        raise SchemaError("invalid benchmark row: " + "; ".join(errs[:10]))


def validate_document(doc: dict, source: str = "benchmark JSON") -> None:
    """Raise :class:`SchemaError` naming *source* and the first problems found."""
    if isinstance(doc, dict) and doc.get("format_version") not in (None, FORMAT_VERSION):
        raise SchemaError(
            f"{source}: format_version {doc.get('format_version')!r} is not supported "
            f"(this radiosity-cl reads version {FORMAT_VERSION})"
        )
    errs = errors(doc, DOCUMENT_SCHEMA, "$")
    if errs:
        raise SchemaError(
            f"{source}: " + "; ".join(errs[:10]) + (f" (+{len(errs) - 10} more)" if len(errs) > 10 else "")
        )
