import math

import pytest


ALPHA = 0.456
# The paper's points (alpha = 0.456): Fig. 2 and the six panels of Fig. 4.
PAPER_POINTS = {
    "fig2": (0.6, 2 * math.pi / 3),
    "fig4a": (0.8, math.pi),
    "fig4b": (0.8, 0.0),
    "fig4c": (0.8, 2 * math.pi / 3),
    "fig4d": (0.6, 2 * math.pi / 3),
    "fig4e": (0.6, 5 * math.pi / 3),
    "fig4f": (0.2, 2 * math.pi / 3),
}


@pytest.fixture(scope="session")
def vds():
    from vdbvp.systems import VDS
    return VDS


def draw_by_type(seed: int, per_type: int, eps_range: dict, max_draws: int):
    """``per_type`` random (eps, alpha, phi, oracle orbit) of each orbit type.

    Each draw targets a type still short of its quota (through its eps range);
    the point is kept for whatever type the oracle finds, if that type still
    needs points. Points are not filtered otherwise.
    """
    import numpy as np

    from vdbvp.audit import vds_oracle as oracle
    rng = np.random.default_rng(seed)
    sample = {t: [] for t in eps_range}
    for k in range(max_draws):
        short = [t for t in eps_range if len(sample[t]) < per_type]
        if not short:
            return sample
        lo, hi = eps_range[short[k % len(short)]]
        p = (float(rng.uniform(lo, hi)), float(rng.uniform(0, 1)),
             float(rng.uniform(0, 2 * math.pi)))
        ref = oracle.periodic_orbit(*p)
        if ref["orbit_type"] in short:
            sample[ref["orbit_type"]].append((*p, ref))
    raise RuntimeError(f"sample quota not met: { {t: len(s) for t, s in sample.items()} }")
