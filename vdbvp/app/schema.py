"""YAML run files: safe reading with line numbers, and the JSON schema of a run.

:func:`read_yaml` reads a bounded file (size, nesting, expanded size with
aliases, integer length), refuses what YAML would accept silently (duplicate
keys, non-text keys, ``.inf``/``.nan``), and resolves scalars the YAML 1.2 way
(``2e-2`` is a number, ``1:30`` and ``yes`` are text). Every error names file,
key path and line. :func:`run_schema` is the schema of a run for one system
(its parameters are the keys of ``fixed``, ``start`` and the orbits), checked
by jsonschema in :func:`validate`. The typed result is built in ``config.py``.
"""

from __future__ import annotations

import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

import jsonschema
import yaml

from ..errors import VdbvpError

MAX_BYTES = 1 << 20       # a run file is a few hundred lines
MAX_DEPTH = 32            # nesting, counting what aliases bring in
MAX_NODES = 100_000       # values after expanding aliases
MAX_INT_DIGITS = 20
MAX_STEPS = 20_000        # continuation steps of one run or branch
MAX_NTST = 400
MAX_SWITCHES = 100        # signature switches of one family, per direction
MAX_SLICES = 200          # planes of a sweep

_STR, _INT, _FLOAT = ("tag:yaml.org,2002:" + t for t in ("str", "int", "float"))
_MERGE = "tag:yaml.org,2002:merge"


class RunFileError(VdbvpError, ValueError):
    """A run file cannot be read or breaks its schema; the message names file, key, line."""


def where_text(path) -> str:
    """``("branches", 0, "start")`` -> ``branches[0].start``."""
    return ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in path) \
        .replace(".[", "[")



# ------------------------------------------------------------------ reading
class _Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 core scalars and a bound on nesting while composing."""

    yaml_implicit_resolvers: dict = {}

    def __init__(self, text):
        super().__init__(text)
        self.depth = 0

    def compose_node(self, parent, index):
        self.depth += 1
        try:
            if self.depth > MAX_DEPTH:
                raise _Refused(self.peek_event().start_mark.line + 1, None,
                               f"nested deeper than {MAX_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


for _tag, _regexp in [
        ("tag:yaml.org,2002:bool", r"true|True|TRUE|false|False|FALSE"),
        ("tag:yaml.org,2002:null", r"~|null|Null|NULL|"),
        (_INT, r"[-+]?[0-9]+"),
        (_FLOAT, r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?"
                 r"|[-+]?\.(inf|Inf|INF)|\.(nan|NaN|NAN)"),
        (_MERGE, r"<<")]:
    _Loader.add_implicit_resolver(_tag, re.compile(rf"^(?:{_regexp})$"), None)


class _Refused(Exception):
    def __init__(self, line, path, message):
        super().__init__(message)
        self.line, self.path, self.message = line, path, message


@dataclass(frozen=True)
class Document:
    """A read YAML file: its data and its node tree (for the line of any key path)."""

    file: str
    data: object
    root: object             # yaml.Node or None

    def line(self, path) -> int:
        """The line of the deepest element of ``path`` that exists (1 if none)."""
        node, line = self.root, 1 if self.root is None else self.root.start_mark.line + 1
        for key in path:
            if isinstance(node, yaml.MappingNode) and isinstance(key, str):
                hit = next(((k, v) for k, v in node.value if k.value == key), None)
                if hit is None:
                    break
                line, node = hit[0].start_mark.line + 1, hit[1]
            elif isinstance(node, yaml.SequenceNode) and isinstance(key, int) \
                    and 0 <= key < len(node.value):
                node = node.value[key]
                line = node.start_mark.line + 1
            else:
                break
        return line

    def where(self, path) -> str:
        """``file: line N: key`` for error messages."""
        return f"{self.file}: line {self.line(path)}: {where_text(path) or 'top level'}"

    def fail(self, path, message: str):
        raise RunFileError(f"{self.where(path)}: {message}")


def read_yaml(path: str | Path) -> Document:
    """Read and check a YAML file; every refusal is a one-line RunFileError."""
    text = _read_text(Path(path))
    loader = None
    try:
        loader = _Loader(text)
        root = loader.get_single_node()
        if root is not None:
            _check_graph(root, loader)
        data = loader.construct_document(root) if root is not None else None
    except _Refused as exc:
        key = f" {where_text(exc.path) or 'top level'}:" if exc.path is not None else ""
        raise RunFileError(f"{path}: line {exc.line}:{key} {exc.message}") from None
    except yaml.YAMLError as exc:
        raise RunFileError(_yaml_message(path, exc, text)) from None
    except RecursionError:
        raise RunFileError(f"{path}: the file is nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()
    return Document(str(path), data, root)


def _read_text(path: Path) -> str:
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise RunFileError(f"{path}: cannot read the run file (not a regular file)")
        with open(path, "rb") as f:
            raw = f.read(MAX_BYTES + 1)
    except OSError as exc:
        raise RunFileError(f"{path}: cannot read the run file ({exc.strerror or exc})") from None
    if len(raw) > MAX_BYTES:
        raise RunFileError(f"{path}: the run file is larger than {MAX_BYTES // 1024} KiB")
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff") or raw[:4] in (b"\0\0\xfe\xff", b"\xff\xfe\0\0"):
        raise RunFileError(f"{path}: the run file is UTF-16 or UTF-32 text; save it as UTF-8")
    if b"\0" in raw:
        line = raw[:raw.index(b"\0")].count(b"\n") + 1
        raise RunFileError(f"{path}: line {line}: a binary file (NUL byte), not a YAML run file")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise RunFileError(f"{path}: line {line}: not UTF-8 text (byte 0x{raw[exc.start]:02x}); "
                           "save the file as UTF-8") from None


def _children(node) -> list:
    if isinstance(node, yaml.MappingNode):
        return [(k.value if isinstance(k, yaml.ScalarNode) else "?", v) for k, v in node.value]
    if isinstance(node, yaml.SequenceNode):
        return list(enumerate(node.value))
    return []


def _check_graph(root, loader) -> None:
    """Every node once (aliases share nodes): expanded size and depth, cycles, keys,
    scalars. Iterative, so a long chain of aliases cannot exhaust the stack."""
    size, depth, open_ = {}, {}, set()
    stack = [(root, (), False)]
    while stack:
        node, path, done = stack.pop()
        line = node.start_mark.line + 1
        if done:
            kids = [c for _, c in _children(node)]
            size[id(node)] = 1 + sum(size[id(c)] for c in kids)
            depth[id(node)] = 1 + max((depth[id(c)] for c in kids), default=0)
            open_.discard(id(node))
            if size[id(node)] > MAX_NODES:
                raise _Refused(line, path, f"expands to more than {MAX_NODES} values "
                               "(through aliases); write the values out or reduce them")
            if depth[id(node)] > MAX_DEPTH:
                raise _Refused(line, path, f"nested deeper than {MAX_DEPTH} levels "
                               "(through aliases)")
            continue
        if id(node) in size:
            continue
        if id(node) in open_:
            raise _Refused(line, path, "a recursive alias (a value that contains itself)")
        open_.add(id(node))
        _check_node(node, path, loader)
        stack.append((node, path, True))
        for key, child in reversed(_children(node)):
            if id(child) in open_:
                raise _Refused(child.start_mark.line + 1, path + (key,),
                               "a recursive alias (a value that contains itself)")
            stack.append((child, path + (key,), False))


def _check_node(node, path, loader) -> None:
    line = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        seen = {}
        for k, _ in node.value:
            if k.tag == _MERGE:
                continue
            if not isinstance(k, yaml.ScalarNode) or k.tag != _STR:
                what = k.value if isinstance(k, yaml.ScalarNode) else "a list or mapping"
                raise _Refused(k.start_mark.line + 1, path, f"a key must be a name (text), not "
                               f"{what!r}; quote it if it is meant as text")
            if k.value in seen:
                raise _Refused(k.start_mark.line + 1, path + (k.value,),
                               f"duplicate key {k.value!r} (lines {seen[k.value]} and "
                               f"{k.start_mark.line + 1}); give each key once")
            seen[k.value] = k.start_mark.line + 1
    elif isinstance(node, yaml.ScalarNode) and node.tag == _INT:
        digits = sum(ch.isdigit() for ch in node.value)
        if digits > MAX_INT_DIGITS:
            raise _Refused(line, path, f"an integer of {digits} digits is too long (at most "
                           f"{MAX_INT_DIGITS}); write it as a float, e.g. 1.5e30")
    elif isinstance(node, yaml.ScalarNode) and node.tag == _FLOAT:
        try:
            value = loader.construct_yaml_float(node)
        except ValueError:
            raise _Refused(line, path, f"{node.value!r} is not a number") from None
        if value != value or value in (float("inf"), float("-inf")):
            raise _Refused(line, path, f"{node.value} is not a finite number")


def _yaml_message(path, exc: yaml.YAMLError, text: str) -> str:
    # the construct left open (context) is where the mistake usually is
    ctx, mark = getattr(exc, "context_mark", None), getattr(exc, "problem_mark", None)
    if "flow" not in (getattr(exc, "context", None) or ""):
        ctx = None                   # a block context starts far above the mistake
    where = ctx or mark
    if where is None and getattr(exc, "position", None) is not None:      # ReaderError
        line = text[:exc.position].count("\n") + 1
        return f"{path}: line {line}: not valid YAML ({str(exc).splitlines()[0]})"
    line = f" line {where.line + 1}:" if where else ""
    what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    if ctx is not None and getattr(exc, "context", None):
        what = f"{exc.context} opened here: {what}" + (f" at line {mark.line + 1}" if mark else "")
    return f"{path}:{line} not valid YAML ({what})"


# ------------------------------------------------------------------- schema
NUMBER = {"type": ["number", "string"]}          # strings are expressions, evaluated later


def _positive(maximum=None) -> dict:
    out = {"type": "number", "exclusiveMinimum": 0}
    return out if maximum is None else {**out, "maximum": maximum}


def _params(names, item) -> dict:
    """An object keyed by the system's parameters (``x-parameters`` words the error)."""
    return {"type": "object", "additionalProperties": False, "x-parameters": list(names),
            "properties": {n: item for n in names}}


_ATLAS = {"type": "object", "additionalProperties": False, "properties": {
    "h0": _positive(), "h_min": _positive(), "h_max": _positive(),
    "h_grow": {"type": "number", "minimum": 1, "maximum": 10},
    "angle_max": _positive(3.1416), "locate_tol": _positive(1e-2),
    "residual_tol": _positive(1e-2),
    "max_steps": {"type": "integer", "minimum": 1, "maximum": MAX_STEPS},
    "fast_iterations": {"type": "integer", "minimum": 0, "maximum": 100},
    "corrector": {"enum": ["ipopt", "newton"]}}}

_COLLOCATION = {"type": "object", "additionalProperties": False, "properties": {
    "ntst": {"type": "integer", "minimum": 1, "maximum": MAX_NTST},
    "ncol": {"type": "integer", "minimum": 2, "maximum": 7},
    "tol": _positive(1e-2),
    "adapt": {"type": "boolean"},
    "max_ntst": {"type": "integer", "minimum": 1, "maximum": MAX_NTST}}}

_NAME = {"type": "string"}                       # the name rule is io.check_name
_TITLE = {"type": "string", "maxLength": 200}
_AXIS = {"type": "object", "additionalProperties": False, "required": ["name", "min", "max"],
         "properties": {"name": {"type": "string"}, "min": NUMBER, "max": NUMBER}}
_PAIR = {"type": "array", "items": NUMBER, "minItems": 2, "maxItems": 2}
_SIZE = lambda hi: {"type": "array", "items": {"type": "integer", "minimum": 2,  # noqa: E731
                                               "maximum": hi}, "minItems": 2, "maxItems": 2}
KINDS = ["crossing_sliding", "switching_sliding", "adding_sliding", "zero_drift"]


def run_schema(parameters) -> dict:
    """The JSON schema of a run file for a system with these parameter names."""
    names = list(parameters)
    branch = {"type": "object", "additionalProperties": False,
              "required": ["name", "kind", "start", "locate"],
              "properties": {
                  "name": _NAME, "kind": {"enum": KINDS},
                  "start": {**_params(names, NUMBER), "minProperties": 1},
                  "locate": {"type": "object", "additionalProperties": False,
                             "required": ["parameter", "direction"],
                             "properties": {"parameter": {"type": "string"},
                                            "direction": {"enum": ["up", "down"]}}},
                  "max_steps": {"type": "integer", "minimum": 1, "maximum": MAX_STEPS},
                  "user_values": {"type": "object", "maxProperties": 8,
                                  "additionalProperties": {"type": "array", "items": NUMBER,
                                                           "minItems": 1, "maxItems": 100}},
                  "on_inadmissible": {"enum": ["stop", "continue"]},
                  "label": {"type": "object", "additionalProperties": False,
                            "required": ["x", "y"], "properties": {"x": NUMBER, "y": NUMBER}}}}
    orbit = {"type": "object", "additionalProperties": False, "x-parameters": names,
             "required": ["name", *names],
             "properties": {"name": _NAME, "title": _TITLE,
                            "periods": {"type": "integer", "minimum": 1, "maximum": 100},
                            **{n: NUMBER for n in names}}}
    panel = {"type": "object", "additionalProperties": False, "required": ["name", "fixed"],
             "properties": {"name": _NAME, "title": _TITLE, "fixed": _params(names, NUMBER)}}
    discover = {"type": "object", "additionalProperties": False, "required": ["grid"],
                "properties": {"grid": _SIZE(200), "verify": _SIZE(400),
                               "max_steps": {"type": "integer", "minimum": 1,
                                             "maximum": MAX_STEPS},
                               "kind": {"enum": ["sliding", "zero_drift"]},
                               "names": {"type": "object", "maxProperties": 100,
                                         "additionalProperties": _PAIR}}}
    # optimize: {maximize|minimize: output, over: {name: [lo, hi]}, fixed, grid}; see
    # docs/optimize.md and vdbvp.app.config.OptimizeSpec
    optimize = {"type": "object", "additionalProperties": False, "required": ["over", "fixed"],
                "properties": {"maximize": {"type": "string"}, "minimize": {"type": "string"},
                               "over": {**_params(names, _PAIR), "minProperties": 1},
                               "fixed": _params(names, NUMBER),
                               "grid": _SIZE(200), "start_grid": _SIZE(50)}}
    family = {"type": "object", "additionalProperties": False,
              "required": ["name", "parameter", "start", "box"],
              "properties": {
                  "name": _NAME, "parameter": {"type": "string"},
                  "start": {**_params(names, NUMBER), "minProperties": 1},
                  "box": _PAIR, "direction": {"enum": ["up", "down", "both"]},
                  "max_steps": {"type": "integer", "minimum": 1, "maximum": MAX_STEPS},
                  "max_switches": {"type": "integer", "minimum": 0,
                                   "maximum": MAX_SWITCHES}}}
    # one parameter: a list of values, or {from, to, num} (checked further in config.py)
    values = {"type": ["array", "object"], "items": NUMBER, "minItems": 1,
              "x-help": "give a list of values or {from: A, to: B, num: N}",
              "maxItems": MAX_SLICES, "additionalProperties": False,
              "required": ["from", "to", "num"],
              "properties": {"from": NUMBER, "to": NUMBER,
                             "num": {"type": "integer", "minimum": 2, "maximum": MAX_SLICES}}}
    sweep = {**_params(names, values), "minProperties": 1, "maxProperties": 1,
             "x-help": "sweep one parameter, e.g. sweep: {alpha: {from: 0.1, to: 0.9, num: 9}}"}
    return {"type": "object", "additionalProperties": False, "required": ["problem"],
            "properties": {
                "problem": _NAME, "title": _TITLE, "system": {"type": "string"},
                "fixed": _params(names, NUMBER),
                "plane": {"type": "object", "additionalProperties": False,
                          "required": ["x", "y"], "properties": {"x": _AXIS, "y": _AXIS}},
                "collocation": _COLLOCATION, "atlas": _ATLAS,
                "branches": {"type": "array", "minItems": 1, "maxItems": 100, "items": branch},
                "orbits": {"type": "array", "minItems": 1, "maxItems": 50, "items": orbit},
                "panels": {"type": "array", "minItems": 1, "maxItems": 12, "items": panel},
                "discover": discover, "optimize": optimize,
                "families": {"type": "array", "minItems": 1, "maxItems": 12,
                             "items": family},
                "sweep": sweep}}


def validate(doc: Document, schema: dict) -> None:
    """The first (shallowest) schema error as a RunFileError naming key and line."""
    errors = sorted(jsonschema.Draft202012Validator(schema).iter_errors(doc.data),
                    key=lambda e: (len(e.absolute_path), list(map(str, e.absolute_path))))
    if not errors:
        return
    e = errors[0]
    p = tuple(e.absolute_path)
    if e.validator == "additionalProperties":
        known = list(e.schema.get("properties", {}))
        extra = sorted(set(e.instance) - set(known))
        key = extra[0] if extra else "?"
        p = p + (key,)
        if "x-parameters" in e.schema and key not in ("name", "title", "periods"):
            msg = f"unknown parameter {key!r} (parameters: {', '.join(e.schema['x-parameters'])})"
        else:
            msg = f"unknown key {key!r} (allowed here: {', '.join(known) or 'none'})"
    elif e.validator == "required":
        msg = e.message.replace("is a required property", "is required")
    else:
        msg = e.message if len(e.message) <= 300 else e.message[:300] + " ..."
        if "x-help" in e.schema:
            msg += f"; {e.schema['x-help']}"
    doc.fail(p, msg)
