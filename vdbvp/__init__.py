"""vdbvp: continuation of periodic orbits of piecewise-smooth (Filippov) systems."""

__version__ = "0.1.0"
