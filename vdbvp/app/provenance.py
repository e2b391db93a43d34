"""Where and with what a result was computed: software versions and the machine."""

from __future__ import annotations

import os
import platform

import numpy as np

from .. import __version__


def versions() -> dict:
    import casadi
    import scipy
    return {"vdbvp": __version__, "python": platform.python_version(),
            "casadi": casadi.__version__, "numpy": np.__version__, "scipy": scipy.__version__}


def machine() -> str:
    """CPU model, core count and Python version, for benchmark and reproduction reports."""
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{model or platform.processor()}, {os.cpu_count()} cores, Python {platform.python_version()}"
