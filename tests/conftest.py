import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the tests' own oracle module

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
