"""docs/tutorial.md runs as written, and its curve is right by the closed form.

On the curve a stick phase is born where the forward slip ends: the slip that
started at the end of the backward slip reaches v = 0 exactly where sin t = mu_f
(the stick region's boundary). That is checked here with an independent closed-form
integration of the slips, not with vdbvp.
"""
import math
import re
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

ROOT = Path(__file__).resolve().parents[1]


def _code() -> str:
    text = (ROOT / "docs" / "tutorial.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "the tutorial has no python block"
    return "\n".join(blocks)


def _forward_end(t0, mf):
    """The end of a forward slip from v = 0 at t0 (v = cos t0 - cos t - mf (t - t0))."""
    v = lambda t: math.cos(t0) - math.cos(t) - mf * (t - t0)  # noqa: E731
    ts = np.linspace(t0 + 1e-6, t0 + 2 * math.pi, 4001)
    vs = [v(x) for x in ts]
    j = next(i for i in range(len(ts) - 1) if vs[i] > 0 >= vs[i + 1])
    return brentq(v, ts[j], ts[j + 1], xtol=1e-15)


def test_tutorial_runs_and_its_curve_is_right(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scope = {}
    exec(compile(_code(), "docs/tutorial.md", "exec"), scope)
    assert (tmp_path / "tutorial-curve.png").stat().st_size > 10_000
    curve = scope["curve"]
    assert curve.kind.value == "crossing_sliding" and len(curve.branch.points) > 20
    # a stick-free orbit {B, F}; the condition: the backward slip ends (v = 0) exactly on
    # the stick boundary sin t* = mu_f, where the forward slip starts tangentially
    # (v'' = cos t* > 0). Check with the closed form that the cycle closes there.
    assert curve.signature == ["B", "F"]
    worst = 0.0
    for mf, mb in curve.params()[2:-2:4]:
        t_star = math.asin(mf)
        t_b = _forward_end(t_star, mf)                 # F: t* -> t_b
        vb = lambda t: math.cos(t_b) - math.cos(t) + mb * (t - t_b)  # noqa: E731
        ts = np.linspace(t_b + 1e-6, t_b + 2 * math.pi, 4001)
        vs = [vb(x) for x in ts]
        j = next(i for i in range(len(ts) - 1) if vs[i] < 0 <= vs[i + 1])
        t_end = brentq(vb, ts[j], ts[j + 1], xtol=1e-15)    # B: t_b -> back to v = 0
        worst = max(worst, abs(t_end - (t_star + 2 * math.pi)))
    assert worst < 1e-7, worst
