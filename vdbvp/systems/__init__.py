"""Built-in hybrid systems."""

from .vds import VDS, make_vds

SYSTEMS = {"vds": make_vds}

__all__ = ["VDS", "make_vds", "SYSTEMS"]
