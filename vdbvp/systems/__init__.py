"""Built-in hybrid systems, and systems by name or by import path (:func:`resolve`)."""

from __future__ import annotations

import importlib
import sys
from dataclasses import dataclass
from pathlib import Path

from ..core.model import HybridSystem
from ..errors import VdbvpError
from .friction_belt import make_friction_belt
from .friction_oscillator import make_friction_oscillator
from .stick_slip_belt import make_stick_slip_belt
from .vds import VDS, make_vds

# name -> factory; a new built-in system is one line here
SYSTEMS = {"vds": make_vds, "friction_oscillator": make_friction_oscillator}
SYSTEMS["friction_belt"] = make_friction_belt
SYSTEMS["stick_slip_belt"] = make_stick_slip_belt


class SystemRefError(VdbvpError, ValueError):
    """A system reference names no built-in system or cannot be imported."""


def resolve(ref, base_dir=None) -> HybridSystem:
    """The system ``ref`` names: a built-in name (``vds``) or ``"package.module:attr"``,
    where attr is a HybridSystem or a callable returning one (a HybridSystem itself is
    returned as it is). ``base_dir`` (the folder of a run file) is on ``sys.path``
    during the import only."""
    if isinstance(ref, HybridSystem):
        return ref
    if not isinstance(ref, str) or not ref.strip():
        raise SystemRefError(f"system {ref!r}: give a built-in name ({', '.join(SYSTEMS)}) "
                             "or an import path 'package.module:attr'")
    if ":" not in ref:
        if ref not in SYSTEMS:
            raise SystemRefError(f"unknown system {ref!r} (built-in: {', '.join(SYSTEMS)}; or "
                                 "give an import path 'package.module:attr')")
        return _checked(SYSTEMS[ref](), ref)
    module_name, _, attr = ref.partition(":")
    if not module_name or not attr or not all(p.isidentifier() for p in module_name.split(".")) \
            or not all(p.isidentifier() for p in attr.split(".")):
        raise SystemRefError(f"system {ref!r}: an import path is 'package.module:attr'")
    obj = _import(module_name, ref, base_dir)
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise SystemRefError(f"system {ref!r}: {module_name} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if callable(obj) and not isinstance(obj, HybridSystem):
        try:
            obj = obj()
        except VdbvpError as exc:
            raise SystemRefError(f"system {ref!r}: {attr}() failed: {exc}") from None
        except Exception as exc:           # a user's factory may raise anything
            raise SystemRefError(f"system {ref!r}: {attr}() failed: "
                                 f"{type(exc).__name__}: {_first_line(exc)}") from None
    return _checked(obj, ref)


def _import(module_name: str, ref: str, base_dir):
    added = str(Path(base_dir).resolve()) if base_dir is not None else None
    if added is not None:
        sys.path.insert(0, added)
    try:
        return importlib.import_module(module_name)
    except Exception as exc:               # SyntaxError, ImportError, errors at import time
        raise SystemRefError(f"system {ref!r}: cannot import {module_name} "
                             f"({type(exc).__name__}: {_first_line(exc)})") from None
    finally:
        if added is not None and added in sys.path:
            sys.path.remove(added)


def _checked(obj, ref: str) -> HybridSystem:
    if not isinstance(obj, HybridSystem):
        raise SystemRefError(f"system {ref!r} is a {type(obj).__name__}, not a HybridSystem "
                             "(or a callable returning one)")
    return obj


def _first_line(exc: BaseException) -> str:
    return (str(exc).strip().splitlines() or [""])[0]


@dataclass(frozen=True)
class VariableInfo:
    name: str
    domain: str
    description: str


@dataclass(frozen=True)
class SystemInfo:
    """What ``vdbvp systems`` shows of a system."""

    name: str
    description: str
    parameters: tuple      # of VariableInfo
    states: tuple          # of VariableInfo
    modes: tuple           # of str

    def as_dict(self) -> dict:
        var = lambda v: {"name": v.name, "domain": v.domain,  # noqa: E731
                         "description": v.description}
        return {"name": self.name, "description": self.description,
                "parameters": [var(v) for v in self.parameters],
                "states": [var(v) for v in self.states], "modes": list(self.modes)}


def describe(name: str) -> SystemInfo:
    """The :class:`SystemInfo` of a built-in system or an import path."""
    factory = SYSTEMS.get(name)
    system = resolve(name)
    text = getattr(system, "description", None) or getattr(factory, "description", None)
    if not text:
        module_name = factory.__module__ if factory else name.partition(":")[0]
        text = (getattr(sys.modules.get(module_name), "__doc__", None) or "").strip()
    info = lambda vs: tuple(VariableInfo(v.name, str(v.domain), v.description)  # noqa: E731
                            for v in vs)
    return SystemInfo(name, (text.splitlines() or [""])[0], info(system.parameters),
                      info(system.states), tuple(system.modes))


def builtin() -> list:
    """The :class:`SystemInfo` of every built-in system, in registry order."""
    return [describe(name) for name in SYSTEMS]


__all__ = ["VDS", "make_vds", "SYSTEMS", "SystemRefError", "resolve", "describe", "builtin",
           "SystemInfo", "VariableInfo"]
