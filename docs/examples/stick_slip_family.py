"""The self-excited orbits of stick_slip_belt, from the Hopf onset to stick-slip.

    x'' + 2 zeta x' + x = -mu(x' - V),   mu(u) = mu_s sgn(u) - k1 u + k3 u^3

The BVP pieces a family run needs, in a plain walk down in the belt speed V
(a continuation with a step control can replace the walk):

* start just below the Hopf point V_H = sqrt((k1 - 2 zeta) / (3 k3)) by
  simulation (the Poincaré map on the section v = 0, downwards);
* continue the pure slip {neg_sec}: one segment ended by the section, period
  free; each solve starts from the previous solution;
* its admissibility margin is the largest v - V < 0 on the orbit: where it
  would reach 0 the orbit grazes the belt speed, and below that the family
  is the stick-slip orbit {neg_belt, stick_neg} (cyclic: its events fix the
  phase), started by simulation;
* stability from the Floquet multipliers (vdbvp.core.floquet).

Run from the repository root:  python docs/examples/stick_slip_family.py
"""
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from vdbvp.core import floquet as fq  # noqa: E402
from vdbvp.core.bvp import SignatureProblem, discretize  # noqa: E402
from vdbvp.core.simulate import periodic_orbit  # noqa: E402
from vdbvp.systems import SYSTEMS  # noqa: E402

FIXED = dict(zeta=0.05, mu_s=0.4, k1=0.3, k3=0.1)
V_HOPF = math.sqrt((FIXED["k1"] - 2 * FIXED["zeta"]) / (3 * FIXED["k3"]))


def largest_v_minus_V(orbit) -> float:
    return max(float(np.max(orbit.sample(200)[1][:, 1])) - orbit.params["V"], -1.0)


def main(step: float = 0.005, V_end: float = 0.6):
    system = SYSTEMS["stick_slip_belt"]()
    V = 0.81                       # near V_H the BVP also has the equilibrium as a solution
    orbit = periodic_orbit(system, dict(FIXED, V=V))
    bvp = discretize(SignatureProblem.for_orbit(orbit))
    guess = orbit
    print(f"V_H = {V_HOPF:.6f}")
    print("     V  type  signature                 period       x_max      x_min   |mu|max stable")
    while V >= V_end:
        sol = bvp.solve(dict(FIXED, V=V), guess)
        orb = sol.to_orbit()
        if orb.orbit_type == "N" and largest_v_minus_V(orb) >= 0:   # past the grazing
            orb = periodic_orbit(system, dict(FIXED, V=V))
            bvp = discretize(SignatureProblem.for_orbit(orb))
            sol = bvp.solve(dict(FIXED, V=V), orb)
            orb = sol.to_orbit()
        fl = fq.floquet(orb)
        mu = max((abs(m) for m in fl.multipliers), default=0.0)
        print(f"{V:.4f}  {orb.orbit_type:4s}  {str(orb.bvp_signature):24s} {orb.period:.9f}  "
              f"{orb.output('x_max'):.7f} {orb.output('x_min'):.7f}  {mu:.4f}   {fl.stable}")
        guess = sol
        V = round(V - step, 10)


if __name__ == "__main__":
    main()
