"""Built-in hybrid systems."""

from .vds import VDS, make_vds

from .friction_oscillator import make_friction_oscillator  # noqa: E402
SYSTEMS = {"vds": make_vds, "friction_oscillator": make_friction_oscillator}

__all__ = ["VDS", "make_vds", "SYSTEMS"]
