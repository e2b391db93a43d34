"""Restarting from saved points, as COCO's restart constructors do."""

from __future__ import annotations

import numpy as np

from .bvp import SignatureProblem, discretize
from ..errors import VdbvpError


class RestartError(VdbvpError):
    pass


def restart_signature(sol, signature: list, drop_tol: float = 1e-6, settings=None):
    """Restart a saved solution with another signature (COCO's restart constructors).

    Segments of ``sol`` shorter than ``drop_tol`` (a stick phase that shrank to
    zero at an SV point, say) are dropped; the remaining ones must match
    ``signature`` in cyclic order. Returns the BVPSolution of the new signature at
    the same parameters, solved by IPOPT.
    """
    sysm = sol.bvp.system
    orbit = sol.to_orbit(anchored=False)
    kept = [s for s in orbit.segments if s.duration > drop_tol]
    names = [s.triplet for s in kept]
    for r in range(len(names)):
        if names[r:] + names[:r] == list(signature):
            kept = kept[r:] + kept[:r]
            break
    else:
        raise RestartError(f"cannot restart {sol.bvp.problem.signature} as {signature}: after "
                       f"dropping segments shorter than {drop_tol:g} the orbit is {names}")
    problem = SignatureProblem(sysm, signature)
    bvp = discretize(problem, settings or sol.bvp.settings)
    n, k = len(sysm.states), bvp.k_phase
    pieces, shift = [], 0.0
    for i, s in enumerate(kept):
        if i and s.t_start < kept[i - 1].t_start:
            shift = orbit.period                     # rotated past the end: next period

        def state(tau, s=s, shift=shift):
            y = np.array(s.states(s.t_start + tau * s.duration)[:n])
            y[k] += shift
            return y
        pieces.append((state, s.duration))
    return bvp.solve(sol.params, bvp.pack(pieces))
