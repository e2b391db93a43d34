"""YAML run files: loading with line numbers and validation against a JSON schema.

jsonschema does the validation (a real validator, not hand-written checks);
PyYAML's node tree gives every key and item its line, so each error names
file, key path and line. Angles may be written as expressions (``2*pi/3``).
"""

from __future__ import annotations

from pathlib import Path

import jsonschema
import yaml

from ..errors import VdbvpError
from ..expressions import evaluate

NUMBER = {"anyOf": [{"type": "number"}, {"type": "string", "pattern": r"^[0-9a-z+\-*/(). ]+$"}]}

_ATLAS = {"type": "object", "additionalProperties": False, "properties": {
    k: {"type": "number", "exclusiveMinimum": 0} for k in
    ("h0", "h_min", "h_max", "h_grow", "angle_max", "locate_tol", "residual_tol")} | {
    "max_steps": {"type": "integer", "minimum": 1},
    "fast_iterations": {"type": "integer", "minimum": 0},
    "corrector": {"enum": ["ipopt", "newton"]}}}

_COLLOCATION = {"type": "object", "additionalProperties": False, "properties": {
    "ntst": {"type": "integer", "minimum": 1, "maximum": 400},
    "ncol": {"type": "integer", "minimum": 2, "maximum": 7},
    "tol": {"type": "number", "exclusiveMinimum": 0},
    "adapt": {"type": "boolean"},
    "max_ntst": {"type": "integer", "minimum": 1}}}

_AXIS = {"type": "object", "additionalProperties": False, "required": ["name", "min", "max"],
         "properties": {"name": {"type": "string"}, "min": NUMBER, "max": NUMBER}}

_BRANCH = {"type": "object", "additionalProperties": False,
           "required": ["name", "kind", "start", "locate"],
           "properties": {
               "name": {"type": "string", "pattern": r"^[A-Za-z0-9_\-]+$"},
               "kind": {"enum": ["crossing_sliding", "switching_sliding", "adding_sliding",
                                 "zero_drift"]},
               "start": {"type": "object", "additionalProperties": NUMBER, "minProperties": 1},
               "locate": {"type": "object", "additionalProperties": False,
                          "required": ["parameter", "direction"],
                          "properties": {"parameter": {"type": "string"},
                                         "direction": {"enum": ["up", "down"]}}},
               "max_steps": {"type": "integer", "minimum": 1},
               "user_values": {"type": "object",
                               "additionalProperties": {"type": "array", "items": NUMBER,
                                                        "minItems": 1}},
               "on_inadmissible": {"enum": ["stop", "continue"]},
               "label": {"type": "object", "additionalProperties": False,
                         "properties": {"x": NUMBER, "y": NUMBER}}}}

RUN_SCHEMA = {
    "type": "object", "additionalProperties": False,
    "required": ["problem"],
    "properties": {
        "problem": {"type": "string", "pattern": r"^[A-Za-z0-9_\-]+$"},
        "title": {"type": "string"},
        "system": {"enum": ["vds"]},
        "fixed": {"type": "object", "additionalProperties": NUMBER},
        "plane": {"type": "object", "additionalProperties": False, "required": ["x", "y"],
                  "properties": {"x": _AXIS, "y": _AXIS}},
        "collocation": _COLLOCATION,
        "atlas": _ATLAS,
        "branches": {"type": "array", "minItems": 1, "items": _BRANCH},
        "orbits": {"type": "array", "minItems": 1, "items": {
            "type": "object", "additionalProperties": False,
            "required": ["name", "eps", "alpha", "phi"],
            "properties": {"name": {"type": "string", "pattern": r"^[A-Za-z0-9_\-]+$"},
                           "title": {"type": "string"}, "eps": NUMBER, "alpha": NUMBER,
                           "phi": NUMBER, "periods": {"type": "integer", "minimum": 1,
                                                      "maximum": 100}}}},
        "panels": {"type": "array", "minItems": 1, "items": {
            "type": "object", "additionalProperties": False, "required": ["name", "fixed"],
            "properties": {"name": {"type": "string", "pattern": r"^[A-Za-z0-9_\-]+$"},
                           "title": {"type": "string"},
                           "fixed": {"type": "object", "additionalProperties": NUMBER}}}},
        "discover": {"type": "object", "additionalProperties": False, "required": ["grid"],
                     "properties": {
                         "grid": {"type": "array", "items": {"type": "integer", "minimum": 2,
                                                             "maximum": 200},
                                  "minItems": 2, "maxItems": 2},
                         "verify": {"type": "array", "items": {"type": "integer", "minimum": 2,
                                                               "maximum": 400},
                                    "minItems": 2, "maxItems": 2},
                         "max_steps": {"type": "integer", "minimum": 1},
                         "kind": {"enum": ["sliding", "zero_drift"]},
                         "names": {"type": "object",
                                   "additionalProperties": {"type": "array", "items": NUMBER,
                                                            "minItems": 2, "maxItems": 2}}}},
    }}


def _lines(node, path=(), out=None) -> dict:
    """Map key paths (tuples) to 1-based line numbers from a composed YAML node."""
    out = {} if out is None else out
    out[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            key = k.value
            out[path + (key,)] = k.start_mark.line + 1
            _lines(v, path + (key,), out)
            out[path + (key,)] = k.start_mark.line + 1
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            _lines(v, path + (i,), out)
    return out


def _where(path) -> str:
    return ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in path).replace(".[", "[")


def load_run(path: str | Path) -> dict:
    """Read and validate a run file; raise VdbvpError naming file, key and line."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise VdbvpError(f"{path}: cannot read the run file ({exc.strerror})")
    try:
        node = yaml.compose(text)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        # the construct left open (context) is where the mistake usually is
        ctx, mark = getattr(exc, "context_mark", None), getattr(exc, "problem_mark", None)
        if "flow" not in (getattr(exc, "context", None) or ""):
            ctx = None                   # a block context starts far above the mistake
        where = ctx or mark
        line = f" line {where.line + 1}:" if where else ""
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        if ctx is not None and getattr(exc, "context", None):
            what = f"{exc.context} opened here: {what}" + \
                (f" at line {mark.line + 1}" if mark else "")
        raise VdbvpError(f"{path}:{line} not valid YAML ({what})")
    if not isinstance(data, dict):
        raise VdbvpError(f"{path}: a run file is a mapping with keys problem, fixed, plane, branches")
    lines = _lines(node) if node is not None else {}
    errors = sorted(jsonschema.Draft202012Validator(RUN_SCHEMA).iter_errors(data),
                    key=lambda e: (len(e.absolute_path), list(map(str, e.absolute_path))))
    if errors:
        e = errors[0]
        p = tuple(e.absolute_path)
        if e.validator == "additionalProperties":
            extra = sorted(set(e.instance) - set(e.schema.get("properties", {})))
            key = extra[0] if extra else "?"
            p = p + (key,)
            allowed = ", ".join(e.schema.get("properties", {})) or "none"
            msg = f"unknown key {key!r} (allowed here: {allowed})"
        elif e.validator == "required":
            msg = e.message.replace("is a required property", "is required")
        else:
            msg = e.message
        line = lines.get(p, lines.get(p[:-1], 1))
        raise VdbvpError(f"{path}: line {line}: {_where(p) or 'top level'}: {msg}")
    return _numbers(data, path, lines)


def _numbers(data: dict, path: Path, lines: dict) -> dict:
    """Evaluate numeric expressions in place, with the line of any bad one."""
    def num(value, where):
        try:
            return evaluate(value)
        except ValueError as exc:
            raise VdbvpError(f"{path}: line {lines.get(where, 1)}: {_where(where)}: {exc}")

    for i, orb in enumerate(data.get("orbits", [])):
        for k in ("eps", "alpha", "phi"):
            orb[k] = num(orb[k], ("orbits", i, k))
    if "orbits" in data:
        data["_lines"], data["_file"] = lines, str(path)
        return data
    for key in ("fixed", "plane"):
        if key not in data:
            raise VdbvpError(f"{path}: line 1: top level: '{key}' is required (or give orbits)")
    data["fixed"] = {k: num(v, ("fixed", k)) for k, v in data["fixed"].items()}
    for i, panel in enumerate(data.get("panels", [])):
        panel["fixed"] = {k: num(v, ("panels", i, "fixed", k)) for k, v in panel["fixed"].items()}
    for ax in ("x", "y"):
        for k in ("min", "max"):
            data["plane"][ax][k] = num(data["plane"][ax][k], ("plane", ax, k))
    for i, br in enumerate(data.get("branches", [])):
        br["start"] = {k: num(v, ("branches", i, "start", k)) for k, v in br["start"].items()}
        if "user_values" in br:
            br["user_values"] = {k: [num(x, ("branches", i, "user_values", k)) for x in v]
                                 for k, v in br["user_values"].items()}
        if "label" in br:
            br["label"] = {k: num(v, ("branches", i, "label", k)) for k, v in br["label"].items()}
    if "discover" in data and "names" in data["discover"]:
        data["discover"]["names"] = {
            k: [num(x, ("discover", "names", k)) for x in v]
            for k, v in data["discover"]["names"].items()}
    data["_lines"] = lines
    data["_file"] = str(path)
    return data
