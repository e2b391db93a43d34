"""Hybrid (piecewise-smooth) systems written once as CasADi expressions.

A :class:`HybridSystem` holds named states and parameters with domains, modes
(vector fields), event functions, reset maps, transition rules and named
segment types (the "triplets" of multi-segment orbits). The same symbolic
definition feeds the simulator (through compiled numeric functions) and the
collocation BVP (symbolically), so a system is written exactly once.

Contract
--------
* States and parameters are scalar ``casadi.SX`` symbols made by
  :meth:`HybridSystem.state` and :meth:`HybridSystem.parameter`.
* A mode's vector field has one entry per state, in declaration order.
* An event is a scalar expression; a transition says in which direction it
  ends a mode (``+1``: crossing upwards, ``-1``: downwards).
* A reset maps the state to a new state (``None`` is the identity).
* Mode choice after an event (and at an initial point) is an ordered list of
  :class:`Rule`; the first rule whose guards are all ``> 0`` wins.
* At most one state is periodic: the phase of a periodic forcing, which
  advances at unit rate (it is time modulo the period). Crossing a multiple of
  its period is the Poincare section of the system. The period may be an
  expression of parameters (``Periodic(2*pi/omega)``): the user writes the
  physical equations (``cos(omega*t)``, wrap event ``2*pi/omega - t``) and the
  toolkit evaluates the period at each parameter point (:meth:`HybridSystem.period`)
  or keeps it symbolic in the BVP (:attr:`HybridSystem.period_expr`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from functools import cached_property
from typing import Iterable, Sequence

import casadi as ca
import numpy as np

from ..errors import ModelError, ParameterError
from .pyfun import python_function


# --------------------------------------------------------------------- domains
@dataclass(frozen=True)
class Interval:
    """Real interval; ``open_lo``/``open_hi`` exclude the end points."""

    lo: float = -math.inf
    hi: float = math.inf
    open_lo: bool = False
    open_hi: bool = False

    def contains(self, x: float) -> bool:
        lo_ok = x > self.lo if self.open_lo else x >= self.lo
        hi_ok = x < self.hi if self.open_hi else x <= self.hi
        return bool(lo_ok and hi_ok)

    def __str__(self) -> str:
        return "%s%g, %g%s" % ("(" if self.open_lo else "[", self.lo, self.hi,
                               ")" if self.open_hi else "]")


def _pi_fraction(bits: int = 2800) -> Fraction:
    """pi to ``bits`` binary digits (~840 decimal), by Machin's formula in integers.

    Enough to reduce any float (up to 2**1024, down to 2**-1074) modulo a
    multiple of pi exactly: the error is below 2**-1700 of the result.
    """
    one = 1 << (bits + 32)                    # 32 guard bits

    def arctan_inv(n: int) -> int:            # arctan(1/n) * one
        total, term, k, sign = 0, one // n, 1, 1
        while term:
            total += sign * (term // k)
            term //= n * n
            k, sign = k + 2, -sign
        return total

    return Fraction(16 * arctan_inv(5) - 4 * arctan_inv(239), one)


PI = _pi_fraction()
ANGLE_RESOLUTION = 1e-3 / (2 * math.pi)   # of the period: coarser float spacing means no angle


@dataclass(frozen=True)
class Periodic:
    """Angle-like quantity defined modulo ``period``.

    A period that is the float nearest to a rational multiple of pi (2*math.pi,
    math.pi/2, ...) means that exact multiple: :meth:`wrap` reduces modulo the
    true 2 pi, not modulo its float.
    """

    period: float = 2 * math.pi

    @cached_property
    def exact_period(self) -> Fraction:
        k = Fraction(self.period / math.pi).limit_denominator(12)
        if k > 0 and float(k * PI) == self.period:
            return k * PI
        return Fraction(self.period)

    def contains(self, x: float) -> bool:
        return math.isfinite(x)

    def wrap(self, x: float) -> float:
        """The exact remainder of ``x`` modulo the period, rounded, in [0, period).

        Refused (ParameterError) where floats next to x are more than 1/6283 of
        the period apart (1e-3 rad for an angle): x then says nothing about the angle.
        """
        x = float(x)
        if not math.isfinite(x):
            raise ParameterError(f"the angle {x} is not a finite number")
        if 0.0 <= x < self.period and Fraction(x) < self.exact_period:
            return x + 0.0                        # -0.0 -> 0.0
        if math.ulp(x) > ANGLE_RESOLUTION * self.period:
            raise ParameterError(f"the angle {x:g} is too large to be meaningful: floats near it "
                                 f"are {math.ulp(x):.3g} apart; give it modulo {self.period:.17g}")
        y = float(Fraction(x) % self.exact_period)
        return 0.0 if y >= self.period else y     # within half an ulp below the period: 0

    def __str__(self) -> str:
        per = self.period
        return "any real (periodic, period %s)" % (
            "%g" % per if isinstance(per, (int, float)) else per)


Domain = Interval | Periodic


@dataclass(frozen=True)
class Variable:
    name: str
    symbol: ca.SX
    domain: Domain
    description: str = ""


# ----------------------------------------------------------------- structure
@dataclass(frozen=True)
class Rule:
    """Choose ``mode`` if every guard expression is ``> 0``; no guard: always."""

    mode: str
    guards: tuple = ()


@dataclass(frozen=True)
class Transition:
    """Leaving ``mode`` when ``event`` crosses zero in ``direction``."""

    mode: str
    event: str
    direction: int
    reset: str
    rules: tuple  # of Rule


@dataclass(frozen=True)
class Triplet:
    """A segment type (vector field, terminating event, reset), as in eq. 18."""

    name: str
    mode: str
    event: str
    reset: str


@dataclass(frozen=True)
class Output:
    """A named scalar of an orbit: the mean over the period of ``expr`` (a
    quadrature of the same name carries it), or its max/min over the orbit."""

    name: str
    expr: ca.SX
    reduce: str = "mean"
    description: str = ""

    REDUCTIONS = ("mean", "max", "min")


@dataclass
class HybridSystem:
    """A piecewise-smooth system; see the module docstring for the contract."""

    name: str
    states: list = field(default_factory=list)
    parameters: list = field(default_factory=list)
    modes: dict = field(default_factory=dict)
    inside: dict = field(default_factory=dict)  # mode -> {label: expr >= 0}
    sliding: set = field(default_factory=set)   # modes that slide on a switching surface
    events: dict = field(default_factory=dict)
    resets: dict = field(default_factory=dict)
    transitions: dict = field(default_factory=dict)  # (mode, event) -> Transition
    initial_rules: tuple = ()
    triplets: dict = field(default_factory=dict)
    quadratures: dict = field(default_factory=dict)
    orbit_types: dict = field(default_factory=dict)  # name -> cyclic mode tuple
    outputs: dict = field(default_factory=dict)      # name -> Output
    wrap: tuple | None = None  # (event name, reset name) of the period wrap or the section
    section_direction: int = 0  # autonomous systems: the section's crossing direction
    _numeric: object = field(default=None, repr=False)

    # ---- declarations
    def state(self, name: str, domain: Domain | None = None, description: str = "") -> ca.SX:
        """A state; ``Periodic(period)`` makes it the forcing phase, where ``period``
        is a number or an expression of parameters declared before (2*pi/omega)."""
        if isinstance(domain, Periodic) and not isinstance(domain.period, (int, float)):
            domain = Periodic(self._period_expression(name, domain.period))
        return self._declare(self.states, name, domain, description)

    def parameter(self, name: str, domain: Domain | None = None, description: str = "") -> ca.SX:
        if isinstance(domain, Periodic) and not isinstance(domain.period, (int, float)):
            raise ModelError(f"{self.name}: parameter {name!r}: a periodic parameter needs a "
                             f"constant period, not {domain.period}")
        return self._declare(self.parameters, name, domain, description)

    def _period_expression(self, name: str, period) -> ca.SX:
        """A forcing period given as an expression: it may use declared parameters only."""
        try:
            expr = ca.SX(period)
        except (NotImplementedError, TypeError, RuntimeError):
            raise ModelError(f"{self.name}: state {name!r}: the period {period!r} is neither a "
                             "number nor a CasADi expression of parameters")
        if expr.numel() != 1:
            raise ModelError(f"{self.name}: state {name!r}: the period must be a scalar")
        allowed = [v.symbol for v in self.parameters]
        for sym in ca.symvar(expr):
            if not any(ca.is_equal(sym, a) for a in allowed):
                raise ModelError(f"{self.name}: state {name!r}: the period {expr} uses {sym}, "
                                 "which is not a parameter declared before this state")
        return expr

    def _declare(self, table, name, domain, description):
        if name in self.state_names + self.parameter_names:
            raise ModelError(f"{self.name}: the name {name!r} is declared twice")
        sym = ca.SX.sym(name)
        table.append(Variable(name, sym, domain or Interval(), description))
        self._numeric = None
        return sym

    def mode(self, name: str, rhs: Sequence, inside: dict | None = None,
             sliding: bool = False) -> None:
        """A vector field. ``inside`` maps a label to an expression that is >= 0
        wherever the mode is the true (Filippov) motion; it drives admissibility.
        ``sliding``: the mode is the Filippov sliding motion on a switching
        surface (a stick); an interior tangency of its boundary is adding-sliding,
        one of a non-sliding mode grazing-sliding."""
        rhs = ca.vertcat(*rhs) if isinstance(rhs, (list, tuple)) else ca.SX(rhs)
        if rhs.numel() != len(self.states):
            raise ModelError(f"{self.name}: mode {name!r} has {rhs.numel()} equations "
                             f"for {len(self.states)} states")
        self.modes[name] = rhs
        self.inside[name] = {k: ca.SX(v) for k, v in (inside or {}).items()}
        (self.sliding.add if sliding else self.sliding.discard)(name)
        self._numeric = None

    def event(self, name: str, expr) -> None:
        self.events[name] = ca.SX(expr)
        self._numeric = None

    def reset(self, name: str, expr: Sequence | None = None) -> None:
        expr = self.y if expr is None else ca.vertcat(*expr)
        if expr.numel() != len(self.states):
            raise ModelError(f"{self.name}: reset {name!r} must give {len(self.states)} values")
        self.resets[name] = expr
        self._numeric = None

    def transition(self, mode: str, event: str, direction: int, reset: str, to) -> None:
        """``to`` is a mode name or a list of ``(mode, guard or [guards] or None)``."""
        for kind, key, table in (("mode", mode, self.modes), ("event", event, self.events),
                                 ("reset", reset, self.resets)):
            if key not in table:
                raise ModelError(f"{self.name}: transition uses unknown {kind} {key!r}")
        if direction not in (-1, 1):
            raise ModelError(f"{self.name}: transition direction must be +1 or -1")
        if self.section_direction and event == self.wrap[0]:
            raise ModelError(f"{self.name}: event {event!r} is the Poincaré section; a "
                             "transition needs an event of its own")
        self.transitions[(mode, event)] = Transition(mode, event, direction, reset,
                                                     self._rules(to))
        self._numeric = None

    def initial(self, to) -> None:
        """Rules choosing the mode at an arbitrary initial state."""
        self.initial_rules = self._rules(to)
        self._numeric = None

    def _rules(self, to) -> tuple:
        if isinstance(to, str):
            to = [(to, None)]
        rules = []
        for target, guards in to:
            if target not in self.modes:
                raise ModelError(f"{self.name}: rule targets unknown mode {target!r}")
            if guards is None:
                guards = ()
            elif not isinstance(guards, (list, tuple)):
                guards = (guards,)
            rules.append(Rule(target, tuple(ca.SX(g) for g in guards)))
        return tuple(rules)

    def triplet(self, name: str, mode: str, event: str, reset: str) -> None:
        for kind, key, table in (("mode", mode, self.modes), ("event", event, self.events),
                                 ("reset", reset, self.resets)):
            if key not in table:
                raise ModelError(f"{self.name}: triplet {name} uses unknown {kind} {key!r}")
        self.triplets[name] = Triplet(name, mode, event, reset)

    def quadrature(self, name: str, integrand) -> None:
        """An integral carried along orbits, e.g. the displacement x = ∫ v dt."""
        self.quadratures[name] = ca.SX(integrand)
        self._numeric = None

    def output(self, name: str, expr, reduce: str = "mean", description: str = "") -> None:
        """A named scalar users read (a CSV column, a run.json key, an objective):
        ``mean`` of ``expr`` over the period, or its ``max``/``min`` over the orbit."""
        if reduce not in Output.REDUCTIONS:
            raise ModelError(f"{self.name}: output {name!r}: reduce must be one of "
                             f"{', '.join(Output.REDUCTIONS)}, not {reduce!r}")
        if name in self.outputs or name in self.parameter_names:
            raise ModelError(f"{self.name}: the name {name!r} is declared twice")
        self.outputs[name] = Output(name, ca.SX(expr), reduce, description)
        if reduce == "mean":
            self.quadrature(name, expr)

    def orbit_type(self, name: str, cyclic_modes: Iterable[str]) -> None:
        self.orbit_types[name] = tuple(cyclic_modes)

    def set_wrap(self, event: str, reset: str) -> None:
        """Name the event and reset that wrap the periodic state (h_2π, g_2π)."""
        self.wrap = (event, reset)

    def set_section(self, event: str, reset: str, direction: int) -> None:
        """An autonomous system's Poincaré section: ``event`` crossing zero in
        ``direction`` (+1 upwards, -1 downwards), with an identity ``reset``.

        It plays the wrap's part: it cuts orbits (the one segment of an orbit
        without events ends on it, a section triplet (mode, event, reset) names
        the cut piece), and it fixes the phase of such an orbit in the BVP, whose
        period is free (the sum of the durations). It is no physical transition."""
        if self.phase_index is not None:
            raise ModelError(f"{self.name}: set_section is for autonomous systems; this one has "
                             "a forcing phase, whose wrap (set_wrap) is the section")
        for kind, key, table in (("event", event, self.events), ("reset", reset, self.resets)):
            if key not in table:
                raise ModelError(f"{self.name}: set_section uses unknown {kind} {key!r}")
        if direction not in (-1, 1):
            raise ModelError(f"{self.name}: section direction must be +1 or -1")
        g = ca.Function("g", [self.y, self.p], [self.resets[reset] - self.y])
        rng = np.random.default_rng(2)
        if any(np.max(np.abs(np.asarray(g(rng.uniform(-1, 1, self.y.numel()),
                                          rng.uniform(0.1, 0.9, self.p.numel()))))) > 1e-14
               for _ in range(3)):
            raise ModelError(f"{self.name}: the section reset {reset!r} must be the identity")
        if any(e == event for (_, e) in self.transitions):
            raise ModelError(f"{self.name}: the section event {event!r} also ends a mode; "
                             "give the section an event of its own")
        self.wrap = (event, reset)
        self.section_direction = direction

    # ---- views
    @property
    def state_names(self) -> list:
        return [v.name for v in self.states]

    @property
    def parameter_names(self) -> list:
        return [v.name for v in self.parameters]

    @property
    def y(self) -> ca.SX:
        return ca.vertcat(*[v.symbol for v in self.states])

    @property
    def p(self) -> ca.SX:
        return ca.vertcat(*[v.symbol for v in self.parameters])

    @property
    def phase_index(self) -> int | None:
        """Index of the periodic (forcing phase) state; None for an autonomous system."""
        found = [i for i, v in enumerate(self.states) if isinstance(v.domain, Periodic)]
        if len(found) > 1:
            raise ModelError(f"{self.name}: at most one periodic state is supported")
        return found[0] if found else None

    @property
    def period_expr(self) -> ca.SX | None:
        """The forcing period as an expression of the parameters ``p`` (None: autonomous)."""
        k = self.phase_index
        return None if k is None else ca.SX(self.states[k].domain.period)

    def period(self, p) -> float | None:
        """The forcing period at parameters ``p`` (vector or ``{name: value}``)."""
        if self.phase_index is None:
            return None
        if isinstance(p, dict):
            p = self.parameter_vector(p)
        T = float(self.numeric().period(np.asarray(p, float)))
        if not (math.isfinite(T) and T > 0):
            raise ParameterError(f"{self.name}: the forcing period {self.period_expr} is {T:g} "
                                 f"at {dict(zip(self.parameter_names, np.asarray(p).ravel()))}; "
                                 "it must be finite and > 0")
        return T

    @property
    def periodic_state(self) -> tuple[int, float] | None:
        """(index, period) of the periodic state, or None (autonomous).

        A period that depends on parameters has no single value (ModelError):
        use :attr:`phase_index` and :meth:`period` (or :attr:`period_expr`)."""
        k = self.phase_index
        if k is None:
            return None
        expr = self.period_expr
        if not expr.is_constant():
            raise ModelError(f"{self.name}: the period {expr} depends on parameters; use "
                             "phase_index and period(p)")
        return k, float(ca.evalf(expr))

    def triplet_for(self, mode: str, event: str, reset: str) -> Triplet | None:
        for trip in self.triplets.values():
            if (trip.mode, trip.event, trip.reset) == (mode, event, reset):
                return trip
        return None

    def event_matching(self, expr) -> str:
        """The event equal to +-``expr`` (checked at random points), e.g. h_b for h_b >= 0."""
        f = ca.Function("e", [self.y, self.p], [ca.SX(expr)])
        rng = np.random.default_rng(0)
        pts = [(rng.uniform(-1, 1, self.y.numel()), rng.uniform(0.1, 0.9, self.p.numel()))
               for _ in range(3)]
        for name, ev in self.events.items():
            g = ca.Function("g", [self.y, self.p], [ev])
            if all(abs(abs(float(f(y, p))) - abs(float(g(y, p)))) < 1e-12 and
                   abs(float(g(y, p))) > 1e-9 for y, p in pts):
                return name
        raise ModelError(f"{self.name}: no event equals {expr}")

    def sliding_side(self, event: str) -> tuple[str, int] | None:
        """(mode, sign) of the sliding mode bounded by ``event``: the mode's inside
        condition is sign * event (stick: -h_f and +h_b for the VDS)."""
        rng = np.random.default_rng(1)
        pts = [(rng.uniform(-1, 1, self.y.numel()), rng.uniform(0.1, 0.9, self.p.numel()))
               for _ in range(3)]
        g = ca.Function("g", [self.y, self.p], [self.events[event]])
        for mode, conds in self.inside.items():
            for expr in conds.values():
                f = ca.Function("f", [self.y, self.p], [expr])
                for sign in (1, -1):
                    if all(abs(float(f(y, p)) - sign * float(g(y, p))) < 1e-12 and
                           abs(float(g(y, p))) > 1e-9 for y, p in pts):
                        return mode, sign
        return None

    # ---- parameters
    def parameter_vector(self, values: dict) -> np.ndarray:
        """Validate a ``{name: value}`` dict and return it in declaration order,
        periodic parameters wrapped into [0, period) (see :meth:`Periodic.wrap`)."""
        unknown = sorted(set(values) - set(self.parameter_names))
        if unknown:
            raise ParameterError(f"unknown parameter {unknown[0]!r} for system {self.name}; "
                                 f"expected {', '.join(self.parameter_names)}")
        out = []
        for var in self.parameters:
            if var.name not in values:
                raise ParameterError(f"missing parameter {var.name!r} (allowed: {var.domain})")
            try:
                x = float(values[var.name])
            except (TypeError, ValueError):
                raise ParameterError(f"parameter {var.name} = {values[var.name]!r} is not a number")
            if not math.isfinite(x) or not var.domain.contains(x):
                hint = f" ({var.description})" if var.description else ""
                raise ParameterError(f"parameter {var.name} = {x:g} is outside its domain "
                                     f"{var.domain}{hint}")
            if isinstance(var.domain, Periodic):
                try:
                    x = var.domain.wrap(x)
                except ParameterError as exc:
                    raise ParameterError(f"parameter {var.name}: {exc}") from None
            out.append(x)
        return np.array(out)

    # ---- numerics
    def numeric(self) -> "NumericSystem":
        if self._numeric is None:
            self._numeric = NumericSystem(self)
        return self._numeric


class NumericSystem:
    """Compiled CasADi functions of a :class:`HybridSystem`, called with numpy."""

    def __init__(self, system: HybridSystem):
        y, p = system.y, system.p
        quad = ca.vertcat(*system.quadratures.values()) if system.quadratures else ca.SX(0, 1)
        self.system = system
        self.n = y.numel()
        self.nq = quad.numel()
        # rhs of the state augmented by the quadratures: one call per ODE step
        fast = python_function        # numeric calls: plain Python, ~1 us instead of ~25 us
        self.rhs = {m: fast(ca.Function(f"rhs_{m}", [y, p], [ca.vertcat(f, quad)]))
                    for m, f in system.modes.items()}
        self.event = {e: fast(ca.Function(f"ev_{e}", [y, p], [g]))
                      for e, g in system.events.items()}
        self.reset = {r: fast(ca.Function(f"reset_{r}", [y, p], [g]))
                      for r, g in system.resets.items()}
        self._rules = {}
        self.inside = {m: ca.Function(f"inside_{m}", [y, p], [ca.vertcat(*c.values())])
                       for m, c in system.inside.items() if c}
        self.quad = ca.Function("quad", [y, p], [quad])
        per = system.period_expr
        self.period = ca.Function("period", [p], [per if per is not None else ca.SX.nan()])
        self._rates = {}
        # what other modules build from the system as it is now (DiscreteBVPs): it goes
        # with this object when the system changes
        self.derived = {}

    def event_rate(self, event: str, mode: str) -> ca.Function:
        """d/dt of an event function along a mode's vector field."""
        key = (event, mode)
        if key not in self._rates:
            s = self.system
            rate = ca.jtimes(s.events[event], s.y, s.modes[mode])
            self._rates[key] = ca.Function(f"rate_{event}_{mode}", [s.y, s.p], [rate])
        return self._rates[key]

    def exits(self, mode: str) -> list:
        return [t for (m, _), t in self.system.transitions.items() if m == mode]

    def guard_values(self, rule: Rule, y: np.ndarray, p: np.ndarray) -> np.ndarray:
        fn = self._rules.get(id(rule))
        if fn is None:
            fn = python_function(ca.Function("guard", [self.system.y, self.system.p],
                                             [ca.vertcat(*rule.guards)]))
            self._rules[id(rule)] = fn
        return np.asarray(fn(y, p)).ravel()

    def choose(self, rules: tuple, y: np.ndarray, p: np.ndarray, tol: float = 1e-12) -> str | None:
        """First rule whose guards are all positive at (y, p).

        A guard within ``tol`` of zero counts as zero: events leave round-off
        (v ~ 1e-17 after v = 0), which must not pick a slip mode.
        """
        for rule in rules:
            if not rule.guards or (self.guard_values(rule, y, p) > tol).all():
                return rule.mode
        return None
