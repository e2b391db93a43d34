"""Phase conditions for autonomous orbits (the period is free).

A cyclic signature with at least one event is phase-fixed by its events, and
an anchored one by its Poincaré section (``HybridSystem.set_section``): the
section triplet's end lies on the section. For continuation, where an orbit
may drift along the section or leave it, AUTO's integral phase condition is
the alternative: with ``SignatureProblem(..., open_section=True)`` the
section triplet no longer has to end on the section, and

    sum over segments of  integral_0^1 < y(tau) - y_ref(tau), y_ref'(tau) > dtau = 0

fixes the phase instead: among the time shifts of the orbit, the one closest
to the reference ``y_ref`` (a solution of the same signature). It is a
:class:`~vdbvp.core.conditions.Condition` like the sliding conditions.
"""

from __future__ import annotations

import numpy as np

from ..errors import SignatureError
from .conditions import Condition, View


def integral_phase(reference) -> Condition:
    """The integral phase condition against ``reference`` (a BVPSolution)."""
    sysm = reference.bvp.system
    if sysm.phase_index is not None:
        raise SignatureError(f"a phase condition is for autonomous systems; {sysm.name} has "
                             f"the forcing phase {sysm.state_names[sysm.phase_index]}, whose wrap "
                             "fixes the phase")

    def build(view: View):
        bvp = view.bvp
        if not bvp.problem.open_section:
            raise SignatureError(f"{bvp.problem!r}: its section already fixes the phase; use "
                                 "SignatureProblem(..., open_section=True) with integral_phase")
        w_ref = reference.resampled(bvp)
        total, const = 0, 0.0
        for i, m in enumerate(bvp.meshes):
            ws = bvp.segment_unknowns(bvp.w_sym, i)[0]
            wr = np.asarray(bvp.segment_unknowns(w_ref, i)[0], float)
            for (_, Z), (_, Zr) in zip(m.intervals(ws), m.intervals(wr)):
                dZr = Zr @ m.C                  # h_k d y_ref / d tau at the Gauss points
                for j in range(m.d):
                    total = total + m.B[j] * (Z[:, j + 1].T @ dZr[:, j])
                    const += m.B[j] * float(Zr[:, j + 1] @ dZr[:, j])
        return total - const
    return Condition("integral_phase", "phase", build, (),
                     "integral of <y - y_ref, y_ref'> over the orbit = 0")
