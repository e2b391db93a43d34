"""Measured curves of cs1: vdbvp with a given corrector and mesh, and the record of a run.

A :class:`Cs1Curve` builds the curve once through the guarded route
(:func:`~vdbvp.core.curves.continue_curve`: simulation, one-parameter walk,
the curve both ways) and then re-runs the two halves of the curve from its
start as often as asked, timing only those runs: CPU time of this process
(``time.process_time``), so other load on the machine counts as little as it
can. Every point of every timed run is judged against the closed form.
"""

from __future__ import annotations

import math
import resource
import time
from dataclasses import asdict, dataclass, field

from .cs1 import ALPHA, PHI0, max_eps_error

ACCURACY = 1e-10                  # the eps error both tools must meet


@dataclass
class Run:
    """One tool, one configuration, one mesh: the curve's size, cost and accuracy."""

    tool: str                     # "vdbvp" or "AUTO-07p"
    config: str                   # corrector, or AUTO's JAC setting
    ntst: int
    ncol: int
    unknowns: int
    points: int
    steps: int
    cpu_s: list = field(default_factory=list)     # one entry per timed repeat
    max_eps_error: float = math.inf
    setup_s: float = 0.0          # CPU before the first timed run (build, walk, compile)
    note: str = ""
    watched: int = 0              # monitors evaluated at every point (vdbvp)

    @property
    def ms_per_step(self) -> float:
        """Median over the repeats of CPU per continuation step."""
        xs = sorted(self.cpu_s)
        return 1e3 * xs[len(xs) // 2] / max(1, self.steps)

    @property
    def accurate(self) -> bool:
        return bool(self.max_eps_error <= ACCURACY)

    def as_dict(self) -> dict:
        return {**asdict(self), "max_eps_error": float(self.max_eps_error),
                "ms_per_step": self.ms_per_step, "accurate": self.accurate}


CORRECTORS = ("ipopt", "newton", "newton-compiled")


def _cpu_with_children() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ru.ru_utime + ru.ru_stime


def make_corrector(name: str, cache_dir: str | None = None):
    """The three configurations: the default IPOPT, Newton with the native LU, and
    Newton with the problem's own functions and loop compiled."""
    from ..core.compiled import CompileOptions
    from ..core.correctors import IpoptCorrector, NewtonCorrector
    native = CompileOptions(cache_dir=cache_dir)
    if name == "ipopt":
        return IpoptCorrector(native=native)
    if name == "newton":
        return NewtonCorrector(native=native)
    if name == "newton-compiled":
        return NewtonCorrector(native=CompileOptions(functions=True, cache_dir=cache_dir))
    raise ValueError(f"unknown corrector configuration {name!r}; one of {CORRECTORS}")


def cs1_spec(max_steps: int | None = None):
    from ..core.curves import CurveKind, CurveSpec
    return CurveSpec(start={"alpha": ALPHA, "phi": PHI0, "eps": 0.6}, plane=("phi", "eps"),
                     locate="eps", direction=1, kind=CurveKind.CROSSING_SLIDING,
                     boxes={"eps": (0.001, 0.999)}, max_steps=max_steps)


MULTIPLIER_KINDS = ("ST", "PD", "NS")


class Cs1Curve:
    """cs1 with one corrector configuration on one mesh, built once, timed on demand.

    The guarded route also watches the Floquet multipliers at every point (ST, PD,
    NS monitors). AUTO-07p computes none for a boundary value problem, so by
    default the timed runs leave those monitors out (the same work as AUTO plus
    vdbvp's admissibility margins); ``multipliers=True`` keeps them.
    """

    def __init__(self, corrector: str, ntst: int, ncol: int, max_steps: int = 600,
                 cache_dir: str | None = None, multipliers: bool = False):
        from ..core.atlas import AtlasOptions
        from ..core.collocation import Collocation
        from ..core.curves import Numerics, continue_curve
        from ..systems import VDS
        c0 = _cpu_with_children()
        numerics = Numerics(Collocation(ntst=ntst, ncol=ncol, adapt=False),
                            AtlasOptions(h0=0.005, h_max=0.02, max_steps=600),
                            make_corrector(corrector, cache_dir))
        self.curve = continue_curve(VDS, cs1_spec(max_steps), numerics)
        self.setup_s = _cpu_with_children() - c0           # a compiler's CPU included
        two, br = self.curve.continuation, self.curve.branch
        start = br.points[br.info["halves"][0]]
        self._start = (start.u[: two.bvp.nw].copy(), two.param_dict(start.u))
        if not multipliers:
            two.manifold.monitors = [m for m in two.manifold.monitors
                                     if m.kind.name not in MULTIPLIER_KINDS]
        config = corrector + (" + multipliers" if multipliers else "")
        self.run = Run("vdbvp", config, ntst, ncol, two.atlas.N, len(br.points),
                       br.steps, setup_s=self.setup_s)
        self.run.max_eps_error = self._error(br)
        self.run.note = "; ".join(str(s) for s in br.stops)

    def _error(self, branch) -> float:
        two = self.curve.continuation
        names = two.problem.system.parameter_names
        i_eps, i_phi = names.index("eps"), names.index("phi")
        ps = [two.params_of(p.u) for p in branch.points]
        return max_eps_error((p[i_eps], p[i_phi]) for p in ps)

    def time_once(self) -> float:
        """CPU seconds of both halves from the start; the points are checked again."""
        from ..core.results import Branch
        two = self.curve.continuation
        w0, params = self._start
        stability = getattr(two, "_stability", None)
        if stability is not None:      # a re-run visits the same points: no cached multipliers
            stability._cache.clear()
        c0 = time.process_time()
        halves = [two.run(two.start(w0, params, {"phi": d})) for d in (-1, +1)]
        cpu = time.process_time() - c0
        br = Branch.join(*halves)
        if not self.run.cpu_s:                   # the monitors timed may differ from the build's
            self.run.points, self.run.steps = len(br.points), br.steps
        if br.steps != self.run.steps:           # a re-run must be the same curve
            raise RuntimeError(f"cs1 with {self.run.config} at {self.run.ntst}x{self.run.ncol}"
                               f": {br.steps} steps, the first run had {self.run.steps}")
        self.run.watched = len(two.manifold.monitors)
        self.run.max_eps_error = max(self.run.max_eps_error, self._error(br))
        self.run.cpu_s.append(cpu)
        return cpu


def _group(monitor) -> str:
    from ..core.admissibility import MarginKey
    if isinstance(monitor.source, MarginKey):
        return "margin monitors"
    if monitor.kind.name in MULTIPLIER_KINDS:
        return "multiplier monitors"
    return f"{monitor.kind.name} monitor"


def breakdown(curve: Cs1Curve) -> dict:
    """CPU ms per step of a run of both halves, by part: the corrector, the tangent, each
    group of monitors, and the rest of the atlas. One extra run with timers around
    those parts (which add a little); the monitors are restored after it."""
    two = curve.curve.continuation
    atlas, spent = two.atlas, {}

    def timed(name, fn):
        def call(*a, **k):
            c0 = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                spent[name] = spent.get(name, 0.0) + time.process_time() - c0
        return call
    monitors = list(two.manifold.monitors)
    saved = [(m, m.fn, m.vector) for m in monitors]
    atlas.correct, atlas.tangent = timed("corrector", atlas.correct), \
        timed("tangent", atlas.tangent)
    shared = {}                                    # a shared vector function: one timer
    for m in monitors:
        m.fn = timed(_group(m), m.fn)
        if m.vector is not None:
            g, i = m.vector
            shared.setdefault(id(g), timed(_group(m), g))
            m.vector = (shared[id(g)], i)
    try:
        steps = 0
        c0 = time.process_time()
        w0, params = curve._start
        for d in (-1, +1):
            steps += two.run(two.start(w0, params, {"phi": d})).steps
        total = time.process_time() - c0
    finally:
        del atlas.correct, atlas.tangent
        for m, fn, vector in saved:
            m.fn, m.vector = fn, vector
    out = {k: 1e3 * v / steps for k, v in spent.items()}
    out["rest of the step"] = 1e3 * total / steps - sum(out.values())
    return out
