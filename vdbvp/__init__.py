"""vdbvp: continuation of periodic orbits of piecewise-smooth (Filippov) systems.

The public API, in the order a user meets it (see docs/tutorial.md):

* the model: :class:`HybridSystem`, :class:`Interval`, :class:`Periodic`, and
  :func:`system` (a built-in system by name, or ``"package.module:attr"``);
* orbits: :func:`periodic_orbit` (exact simulation), :func:`solve_orbit`
  (collocation), :func:`floquet` (multipliers with saltation matrices);
* a signature problem and its discretisation: :class:`SignatureProblem`,
  :class:`Collocation`, :func:`discretize`;
* curves of sliding bifurcations with the runner's guards: :class:`CurveSpec`,
  :class:`Numerics`, :func:`continue_curve`, :func:`switch_at_vanishing`;
* families of orbits in one parameter: :func:`continue_family`; optima of a named
  output: :func:`optimize`;
* strategies: :class:`IpoptCorrector`, :class:`NewtonCorrector`,
  :class:`IllinoisLocator`, :class:`AtlasOptions`, :class:`CompileOptions`,
  mesh adaptation :class:`Equidistribution` (default) or :class:`Bisection`;
* results: :class:`Branch`, :class:`SpecialPoint`, :class:`PointKind`,
  :class:`StopReason`, :class:`Curve`; reading a run back: :func:`read_branch`.

Names are imported on first use, so that ``import vdbvp`` (and the command
line) stays fast.
"""

__version__ = "0.2.0"

_EXPORTS = {
    "HybridSystem": "core.model", "Interval": "core.model", "Periodic": "core.model",
    "periodic_orbit": "core.simulate", "SimOptions": "core.simulate",
    "solve_orbit": "core.bvp", "SignatureProblem": "core.bvp", "discretize": "core.bvp",
    "Collocation": "core.collocation", "MeshAdapter": "core.collocation",
    "Equidistribution": "core.collocation", "Bisection": "core.collocation",
    "floquet": "core.floquet", "monodromy": "core.floquet",
    "admissibility": "core.admissibility",
    "CurveSpec": "core.curves", "CurveKind": "core.curves", "Numerics": "core.curves",
    "Curve": "core.curves", "continue_curve": "core.curves",
    "switch_at_vanishing": "core.curves",
    "continue_family": "core.families", "Family": "core.families",
    "optimize": "core.optimize", "Optimum": "core.optimize",
    "CompileOptions": "core.compiled",
    "Continuation": "core.continuation", "AtlasOptions": "core.atlas",
    "IpoptCorrector": "core.correctors", "NewtonCorrector": "core.correctors",
    "IllinoisLocator": "core.locators",
    "Branch": "core.results", "SpecialPoint": "core.results", "PointKind": "core.results",
    "StopReason": "core.results", "LocateStatus": "core.results",
    "VdbvpError": "errors", "read_branch": "io",
}


def system(ref):
    """A built-in system by name (``"vds"``, ...) or ``"package.module:attr"``."""
    from .systems import resolve
    return resolve(ref)


def __getattr__(name):
    if name in _EXPORTS:
        import importlib
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'vdbvp' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_EXPORTS))


__all__ = ["system", *_EXPORTS]
