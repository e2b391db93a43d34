"""Built-in hybrid systems, and systems named by an import path."""

from .friction_oscillator import make_friction_oscillator
from .vds import VDS, make_vds

SYSTEMS = {"vds": make_vds, "friction_oscillator": make_friction_oscillator}


def resolve(ref):
    """A HybridSystem from a built-in name or ``"package.module:attr"`` (a system or a
    factory returning one); a HybridSystem is returned as it is."""
    import importlib

    from ..core.model import HybridSystem
    from ..errors import ModelError
    if isinstance(ref, HybridSystem):
        return ref
    if ref in SYSTEMS:
        return SYSTEMS[ref]()
    if not isinstance(ref, str) or ":" not in ref:
        raise ModelError(f"unknown system {ref!r}; built in: {', '.join(SYSTEMS)}, or give "
                         "'package.module:attr'")
    mod, attr = ref.split(":", 1)
    try:
        obj = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError) as exc:
        raise ModelError(f"system {ref!r}: {exc}") from None
    obj = obj() if callable(obj) and not isinstance(obj, HybridSystem) else obj
    if not isinstance(obj, HybridSystem):
        raise ModelError(f"system {ref!r} is a {type(obj).__name__}, not a HybridSystem")
    return obj


__all__ = ["VDS", "make_vds", "SYSTEMS", "resolve"]
