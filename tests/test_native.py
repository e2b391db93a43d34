"""Native code of the corrector: compiled CasADi functions, the sparse LU
refactorisation, the Newton loop in C, and their fallbacks; the flat margin layout.

Expected values come from closed forms (a circle, explicit derivatives), from
numpy's dense solve, or from the independent orbit evaluator of the margins.
"""

import math
import pickle
import warnings

import casadi as ca
import numpy as np
import pytest

from vdbvp.core.admissibility import MarginKey, MarginKind, NodeMargins, admissibility
from vdbvp.core.atlas import Atlas, AtlasOptions, Manifold
from vdbvp.core.bvp import SignatureProblem, discretize
from vdbvp.core.compiled import BuildError, CompileOptions, FastFunction, build_library, \
    casadi_source
from vdbvp.core.correctors import ArclengthSystem, CorrectorError, NewtonCorrector
from vdbvp.core.kernel import Kernel
from vdbvp.core.simulate import periodic_orbit
from vdbvp.core.sparselu import SparseLU


@pytest.fixture(scope="module")
def native(tmp_path_factory):
    """A private cache: each test module builds its libraries once."""
    return CompileOptions(cache_dir=str(tmp_path_factory.mktemp("native")))


def _pattern(n, rng):
    """A Jacobian-like pattern: banded, one dense row (arclength), two dense columns."""
    A = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - 2), min(n, i + 3)):
            A[i, j] = rng.uniform(-1, 1)
        A[i, i] += 4.0
    A[-1, :] = rng.uniform(0.1, 1, n)
    A[:, [0, n - 1]] = rng.uniform(-1, 1, (n, 2))
    return A


def _lu(A, native):
    nz = A != 0
    lu = SparseLU(*_csc_pattern(nz), A.shape[0], native)
    return lu, nz


def _csc_pattern(nz):
    colind = np.concatenate([[0], np.cumsum(nz.sum(axis=0))])
    row = np.concatenate([np.nonzero(nz[:, j])[0] for j in range(nz.shape[1])])
    return colind, row


def _values(A, nz):
    return np.concatenate([A[nz[:, j], j] for j in range(A.shape[1])])


# ------------------------------------------------------------------ sparse LU
def test_native_lu_solves_like_a_dense_solve_across_values(native):
    rng = np.random.default_rng(3)
    A = _pattern(40, rng)
    lu, nz = _lu(A, native)
    assert lu.native, lu.fallback
    for k in range(6):                             # same pattern, new values: refactorised
        B = A * (1 + 0.05 * k * rng.standard_normal(A.shape)) * nz
        b = rng.standard_normal(40)
        lu.factor(_values(B, nz))
        assert np.allclose(lu.solve(b), np.linalg.solve(B, b), rtol=1e-10, atol=1e-12)
    assert lu.repivots == 1                        # small changes keep the first order


def test_a_pivot_the_order_cannot_take_repivots(native):
    A = np.array([[10.0, 1.0], [1.0, 10.0]])
    lu, nz = _lu(A, native)
    lu.factor(_values(A, nz))
    B = np.array([[1e-12, 1.0], [1.0, 1.0]])       # the first pivot is now tiny
    lu.factor(_values(B, nz))
    assert lu.repivots == 2
    assert np.allclose(lu.solve([1.0, 2.0]), np.linalg.solve(B, [1.0, 2.0]), rtol=1e-12)


def test_singular_matrix_is_an_error_not_a_solution(native):
    A = np.ones((2, 2))
    lu, nz = _lu(A, native)
    with pytest.raises(RuntimeError):
        lu.factor(_values(A, nz))


def test_without_a_compiler_superlu_is_used_and_the_reason_kept(tmp_path):
    bad = CompileOptions(cc=str(tmp_path / "no-such-cc"), cache_dir=str(tmp_path / "c"))
    A = _pattern(12, np.random.default_rng(1))
    with pytest.warns(RuntimeWarning, match="interpreted"):
        lu, nz = _lu(A, bad)
    assert not lu.native and "no-such-cc" in lu.fallback
    lu.factor(_values(A, nz))
    b = np.arange(12.0)
    assert np.allclose(lu.solve(b), np.linalg.solve(A, b), rtol=1e-12)


# ------------------------------------------------------------------ compiled functions
def _f():
    x = ca.SX.sym("x", 2)
    y = ca.vertcat(ca.sin(x[0]) * x[1], ca.exp(x[1]))
    return ca.Function("tf_f", [x], [y, ca.jacobian(y, x)])


def test_compiled_function_gives_the_closed_form(native):
    fn = _f()
    opts = CompileOptions(functions=True, cache_dir=native.cache_dir)
    fast = FastFunction(fn, build_library(casadi_source([fn]), "tf_f", opts))
    assert fast.compiled
    x0, x1 = 0.3, -0.7
    y, jac = fast([x0, x1])
    assert np.allclose(y, [math.sin(x0) * x1, math.exp(x1)], rtol=1e-15)
    # nonzeros in CasADi's column-compressed order: d/dx0 of y0, d/dx1 of y0 and y1
    assert np.allclose(jac, [math.cos(x0) * x1, math.sin(x0), math.exp(x1)], rtol=1e-15)
    interp = FastFunction(fn)                      # CasADi's evaluator on buffers
    assert not interp.compiled and np.array_equal(interp([x0, x1])[1], jac)


def test_a_built_library_is_reused_from_the_cache(tmp_path):
    log = tmp_path / "calls"
    cc = tmp_path / "cc"
    cc.write_text(f'#!/bin/sh\necho x >> "{log}"\nexec gcc "$@"\n')
    cc.chmod(0o755)
    opts = CompileOptions(cc=str(cc), cache_dir=str(tmp_path / "cache"))
    src = "int vdbvp_seven(void) { return 7; }\n"
    assert build_library(src, "seven", opts).vdbvp_seven() == 7
    assert build_library(src, "seven", opts).vdbvp_seven() == 7
    assert log.read_text().count("x") == 1          # the second build is the cached one


def test_a_cache_folder_others_can_write_is_refused(tmp_path):
    folder = tmp_path / "shared"
    folder.mkdir()
    folder.chmod(0o777)
    with pytest.raises(BuildError, match="not private"):
        build_library("int f(void) { return 1; }\n", "f", CompileOptions(cache_dir=str(folder)))
    assert not list(folder.iterdir())             # nothing was built there


# ------------------------------------------------------------------ the Newton loop in C
def _circle():
    u = ca.SX.sym("u", 2)
    return Manifold(u, u[0] ** 2 + u[1] ** 2 - 1, {"x": 0, "y": 1})


def _walk(corrector, steps=40):
    atlas = Atlas(_circle(), AtlasOptions(h0=0.1, h_max=0.2, max_steps=steps), corrector)
    start = atlas.initial(np.array([1.0, 0.0]), np.array([0.0, 1.0]))
    return atlas, atlas.run(start)


def test_compiled_newton_walks_the_circle_like_the_python_loop(native):
    full = CompileOptions(functions=True, cache_dir=native.cache_dir)
    atlas_c, br_c = _walk(NewtonCorrector(native=full, fallback=False))
    _, br_p = _walk(NewtonCorrector(native=None, fallback=False))
    assert atlas_c.system.kernel.compiled
    assert len(br_c.points) == len(br_p.points) > 20
    for pc, pp in zip(br_c.points, br_p.points):
        assert abs(np.hypot(*pc.u) - 1) < 1e-12           # on the circle
        assert np.allclose(pc.u, pp.u, atol=1e-12)
        assert pc.iterations == pp.iterations
        # the step's tangent comes from a chord LU (a predictor away): near the exact one,
        # which a fresh factorisation at the point gives: orthogonal to the radius
        exact = atlas_c.tangent(pc.u, pc.t)
        assert abs(exact @ pc.u) < 1e-12 and abs(pc.t @ pc.u) < 1e-2


def test_compiled_newton_reports_a_nan_residual(native):
    u = ca.SX.sym("u", 2)
    m = Manifold(u, ca.sqrt(u[0]) + u[1] - 1, {"x": 0, "y": 1})
    system = ArclengthSystem(m, CompileOptions(functions=True, cache_dir=native.cache_dir))
    corr = NewtonCorrector(native=system.native, fallback=False)
    with pytest.raises(CorrectorError):
        corr.correct(system, np.array([-1.0, 0.5]), np.array([0.0, 1.0]), 1e-9)


def test_kernel_without_a_compiler_runs_interpreted(tmp_path):
    u, par = ca.SX.sym("u", 2), ca.SX.sym("p", 4)
    g = ca.vertcat(u[0] ** 2 + u[1] ** 2 - 1, ca.dot(par[2:], u - par[:2]))
    bad = CompileOptions(functions=True, cc=str(tmp_path / "none"), cache_dir=str(tmp_path))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        k = Kernel(u, par, g, ca.jacobian(g, u), bad)
    assert not k.compiled and "none" in k.fallback and not k.lu.native
    r = k.factor(np.array([0.6, 0.8]), np.array([0.6, 0.8, 0.0, 1.0]))
    assert np.allclose(r, 0, atol=1e-15)


# ------------------------------------------------------------------ the flat margins
def test_margin_keys_pickle_without_their_cached_hash():
    key = MarginKey(2, MarginKind.GUARD, "forward -> backward")
    hash(key)
    back = pickle.loads(pickle.dumps(key))
    assert back == key and "_hash" not in back.__dict__ and {key: 1}[back] == 1


@pytest.mark.parametrize("eps, phi", [(0.6, 2 * math.pi / 3), (0.8, 2 * math.pi / 3),
                                      (0.8, math.pi), (0.2, 2 * math.pi / 3)])
def test_node_margins_agree_with_the_orbit_evaluator(vds, eps, phi):
    """Collocation nodes (one flat vector) against the simulated orbit sampled densely:
    the same keys, transversality, guards and durations to the collocation error."""
    params = {"eps": eps, "alpha": 0.456, "phi": phi}
    orbit = periodic_orbit(vds, params)
    bvp = discretize(SignatureProblem(vds, orbit.signature))
    sol = bvp.solve(params, orbit)
    nodes = NodeMargins(bvp)(sol.w, sol.p)
    ref = admissibility(orbit)
    ref_keys = {m.key for m in ref.margins if m.kind is not MarginKind.INSIDE}
    assert {k for k in nodes if k.kind is not MarginKind.INSIDE} == ref_keys
    for k in ref_keys:
        assert nodes[k].value == pytest.approx(ref[k].value, abs=1e-7), k
        assert nodes.value(k) == nodes[k].value
    assert math.isnan(nodes.value(MarginKey(99, MarginKind.DURATION)))
    assert len(nodes) == len(list(nodes)) == len(dict(nodes))
