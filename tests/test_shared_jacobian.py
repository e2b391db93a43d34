"""Continuations of one signature at other fixed parameter values share the arclength
Jacobian (Manifold.constants): the shared one, at the values, is the Jacobian built
with the values as constants; a value that cancels a term takes its own, sparser one."""

import casadi as ca
import numpy as np

from vdbvp.core import correctors
from vdbvp.core.bvp import SignatureProblem
from vdbvp.core.continuation import Continuation
from vdbvp.core.simulate import periodic_orbit
from vdbvp.systems.vds import VDS


def _continuation(alpha):
    orbit = periodic_orbit(VDS, {"eps": 0.5, "alpha": 0.3, "phi": 1.0})
    return Continuation(SignatureProblem.for_orbit(orbit), ["eps"],
                        {"alpha": alpha, "phi": 1.0}, [])


def _with_constants(c):
    """(g, dg/du) as before the sharing: the fixed values as constants of F."""
    bvp = c.bvp
    p = ca.vertcat(*[c.p_sym_free[0] if n == "eps" else c.fixed[n]
                     for n in VDS.parameter_names])
    F = ca.Function("F", [bvp.w_sym, bvp.p_sym], [bvp.F_expr])(bvp.w_sym, p)
    s = c.atlas.system
    N = c.u_sym.numel()
    up, tp = ca.SX.sym("up", N), ca.SX.sym("tp", N)
    g = ca.vertcat(F, ca.dot(tp * ca.DM(s.weights), c.u_sym - up))
    return ca.Function("old", [c.u_sym, ca.vertcat(up, tp)], [g, ca.jacobian(g, c.u_sym)])


def test_other_fixed_values_share_one_jacobian_with_the_same_values():
    correctors._SHARED.clear()
    rng = np.random.default_rng(0)
    for alpha in (0.3, 0.7, 0.0):
        c = _continuation(alpha)
        s = c.atlas.system
        old = _with_constants(c)
        x, par = rng.standard_normal(s.N), rng.standard_normal(2 * s.N)
        g0, J0 = old(x, par)
        g1, J1 = ca.Function("new", [s.u, s.par], [s.g, s._jac])(x, par)
        assert J1.sparsity() == J0.sparsity()           # alpha = 0: fewer nonzeros
        assert np.array_equal(np.array(g1), np.array(g0))
        assert np.array_equal(np.array(J1.nonzeros()), np.array(J0.nonzeros()))
    assert len(correctors._SHARED) == 1
