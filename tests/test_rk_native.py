"""The quiet steps in C (vdbvp.core.rk_native) take the Python loop's steps to the bit.

Expected values come from the Python loop of the same simulator (SimOptions.native
None), which test_rk.py checks against closed forms and scipy's DOP853: the C loop
is a re-implementation of that loop, so equality is exact (==), not a tolerance.
Parametrised over systems: the VDS at a point of each orbit type (stick, slip and
stick-free), the forced friction oscillator, and the autonomous stick-slip belt
(its section map, where the time is the section); also a run longer than one C
call (CHUNK steps), the step budget, and a compiler that does not exist.
"""
import dataclasses
import math
import warnings

import numpy as np
import pytest

from vdbvp.app.discover import FAST as DISCOVERY
from vdbvp.core import rk_native
from vdbvp.core.compiled import CompileOptions
from vdbvp.core.poincare import periodic_orbit as section_orbit
from vdbvp.core.simulate import SimOptions, periodic_orbit
from vdbvp.errors import SimulationError
from vdbvp.systems import SYSTEMS
from vdbvp.systems.vds import VDS

NATIVE = CompileOptions(functions=True)
FAST = dataclasses.replace(DISCOVERY, native=None)          # discovery's options, in Python
VDS_POINTS = [(math.pi, 0.8), (0.0, 0.8), (2 * math.pi / 3, 0.8), (2 * math.pi / 3, 0.6),
              (5 * math.pi / 3, 0.6), (2 * math.pi / 3, 0.2)]     # E1 .. E6 (the paper's Fig. 4)


def _fingerprint(orbit) -> list:
    """Everything a run decides: modes, events, switch times, states at the switches."""
    return [(s.mode, s.event, s.t_start, s.t_end, tuple(s.states(s.t_end)))
            for s in orbit.segments] + [orbit.info.get("isolation")]


@pytest.fixture(autouse=True)
def calls(monkeypatch):
    """C calls made: a comparison of the Python loop with itself would prove nothing."""
    n = [0]
    advance = rk_native.NativeSteps.advance

    def counted(self, *args):
        n[0] += 1
        return advance(self, *args)
    monkeypatch.setattr(rk_native.NativeSteps, "advance", counted)
    return n


def _both(fn, options: SimOptions, calls):
    py = fn(options)
    assert calls[0] == 0
    c = fn(dataclasses.replace(options, native=NATIVE))
    assert calls[0] > 0
    calls[0] = 0
    return py, c


@pytest.mark.parametrize("phi,eps", VDS_POINTS)
def test_vds_orbits_are_the_same_to_the_bit(phi, eps, calls):
    run = lambda o: periodic_orbit(VDS, dict(alpha=0.456, phi=phi, eps=eps), o)  # noqa: E731
    py, c = _both(run, FAST, calls)
    assert _fingerprint(py) == _fingerprint(c)
    assert py.orbit_type == c.orbit_type


def test_the_friction_oscillator_and_longer_runs_than_one_call(calls):
    system = SYSTEMS["friction_oscillator"]()
    pt = dict(k=1.0, c=0.1, A=1.5, mu=0.5)
    for opt in (FAST, SimOptions(max_step=2 * math.pi / (3 * rk_native.CHUNK))):
        py, c = _both(lambda o: periodic_orbit(system, pt, o, allow_family=True), opt, calls)
        assert _fingerprint(py) == _fingerprint(c)
    # steps are at most 2 pi / (3 CHUNK): a mode longer than 2 pi / 3 took several C calls
    assert max(s.duration for s in c.segments) > 2 * math.pi / 3


def test_the_autonomous_section_map(calls):
    system = SYSTEMS["stick_slip_belt"]()
    pt = dict(V=0.6, zeta=0.05, mu_s=0.4, k1=0.3, k3=0.1)
    py, c = _both(lambda o: section_orbit(system, pt, options=o), SimOptions(rtol=1e-10), calls)
    assert _fingerprint(py) == _fingerprint(c)


def test_the_step_budget_is_the_same(calls):
    pt = dict(alpha=0.456, phi=1.0, eps=0.3)
    opt = SimOptions(max_step=0.001, max_steps_per_mode=700)
    msgs = []
    for o in (opt, dataclasses.replace(opt, native=NATIVE)):
        with pytest.raises(SimulationError, match="took more than 700 steps") as exc:
            periodic_orbit(VDS, pt, o)
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1] and calls[0] > 0


def test_without_a_compiler_the_python_loop_runs_and_says_so(tmp_path, calls):
    bad = CompileOptions(functions=True, cc=str(tmp_path / "no-such-cc"), cache_dir=str(tmp_path))
    pt = dict(alpha=0.456, phi=2 * math.pi / 3, eps=0.2)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        got = periodic_orbit(VDS, pt, dataclasses.replace(FAST, native=bad))
    assert any("interpreted path" in str(w.message) for w in seen) and calls[0] == 0
    assert _fingerprint(got) == _fingerprint(periodic_orbit(VDS, pt, FAST))
    assert np.isfinite(got.info["isolation"])


def test_a_cache_folder_that_cannot_be_made_falls_back_too(tmp_path, calls):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    bad = CompileOptions(functions=True, cache_dir=str(blocker / "cache"))
    pt = dict(alpha=0.456, phi=math.pi, eps=0.8)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        got = periodic_orbit(VDS, pt, dataclasses.replace(FAST, native=bad))
    assert any("cache folder" in str(w.message) for w in seen) and calls[0] == 0
    assert _fingerprint(got) == _fingerprint(periodic_orbit(VDS, pt, FAST))
