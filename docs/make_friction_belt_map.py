"""The (omega, V) plane of friction_belt at F = 0.3, explored with the closed-form
oracle (vdbvp/audit/belt_oracle.py); draws docs/friction-belt-map.png.

    python docs/make_friction_belt_map.py --compute   # ~30 min on one core: writes the JSON
    python docs/make_friction_belt_map.py             # draws the figure from the JSON

(a) What the motion from rest at t = 0 settles on within 400 forcing periods,
    on a 53 x 60 grid: a period-one orbit of a given type, a period-m cycle, a
    neutral pure slip (quasi-periodic; at rational omega = p/q it repeats
    after q periods, which is still a family, not an orbit), or nothing.
(b) The isolated period-one orbits the oracle finds on a 14 x 13 grid (the
    pure slip in closed form, stick orbits as roots of the exit-time map,
    crossing orbits by Newton), marked by the type of the stable one, or as
    unstable only / none.
Curves: the pure slip x = F + K cos(omega t) grazes the belt speed on
V = omega / (1 - omega^2) (it is an orbit above it); at omega = 1/2 and 1/3
above that curve the period-one orbits are not isolated.
"""
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from vdbvp.audit import belt_oracle as oracle  # noqa: E402

F = 0.3
DATA = ROOT / "docs" / "friction-belt-map.json"
FIGURE = ROOT / "docs" / "friction-belt-map.png"
LETTER = {"stick": "S", "slip_neg": "N", "slip_pos": "P"}


def letters(modes):
    return "".join(LETTER[m] for m in modes)


def settle_label(omega, V):
    try:
        a = oracle.attractor(omega, F, V, periods=400)
    except oracle.Chattering:
        return "chattering"
    if a.period is not None and set(a.modes) == {"slip_neg"}:
        return "N neutral"
    if a.period == 1:
        return letters(a.modes)
    if a.period is not None:
        return f"period {a.period}"
    return "N neutral" if set(a.modes) == {"slip_neg"} else "no settling"


def orbit_label(omega, V):
    found = oracle.periodic_orbits(omega, F, V, n_grid=160)
    stable = [o for o in found.orbits if o.kind == "pure_slip" or abs(o.multiplier) < 1]
    return {"family": found.family is not None,
            "orbits": [[letters(o.cyclic_modes), float(o.multiplier)] for o in found.orbits],
            "stable": letters(stable[0].cyclic_modes) if stable else None}


def compute():
    oms = np.round(np.linspace(0.3, 0.95, 53) + 0.0013, 6)     # off the rationals p/q
    Vs = np.round(np.linspace(0.02, 1.5, 60), 6)
    settle = []
    for V in Vs:
        settle.append([settle_label(float(w), float(V)) for w in oms])
        print(f"settle V = {V:.3f}", flush=True)
    oms2 = np.round(np.linspace(0.3, 0.95, 14) + 0.0013, 6)
    Vs2 = np.round(np.linspace(0.03, 1.47, 13), 6)
    orbits = []
    for V in Vs2:
        orbits.append([orbit_label(float(w), float(V)) for w in oms2])
        print(f"orbits V = {V:.3f}", flush=True)
    DATA.write_text(json.dumps({"F": F, "omega": oms.tolist(), "V": Vs.tolist(), "settle": settle,
                                "omega2": oms2.tolist(), "V2": Vs2.tolist(), "orbits": orbits}))


def draw():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    d = json.loads(DATA.read_text())
    labels = sorted({c for row in d["settle"] for c in row})
    code = {c: i for i, c in enumerate(labels)}
    grid = np.array([[code[c] for c in row] for row in d["settle"]])
    colours = plt.get_cmap("tab20")(np.arange(len(labels)) % 20)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.6), sharey=True)
    om, V = np.array(d["omega"]), np.array(d["V"])
    axes[0].pcolormesh(om, V, grid, cmap=ListedColormap(colours), shading="nearest")
    handles = [plt.Rectangle((0, 0), 1, 1, color=colours[code[c]]) for c in labels]
    axes[0].legend(handles, labels, fontsize=7, loc="upper right", ncol=2, framealpha=0.9)
    axes[0].set_title("(a) what the motion from rest settles on (400 periods)")
    types = sorted({o["stable"] or "-" for row in d["orbits"] for o in row})
    marks = {t: plt.get_cmap("tab10")(i % 10) for i, t in enumerate(types)}
    for V2, row in zip(d["V2"], d["orbits"]):
        for w2, o in zip(d["omega2"], row):
            if o["stable"]:
                axes[1].plot(w2, V2, "o", color=marks[o["stable"]], ms=6)
            elif o["orbits"]:
                axes[1].plot(w2, V2, "o", mfc="none", mec="k", ms=6)
            else:
                axes[1].plot(w2, V2, "x", color="r", ms=6)
            if o["family"]:
                axes[1].plot(w2, V2, "s", mfc="none", mec="m", ms=10)
    h = [plt.Line2D([], [], marker="o", ls="", color=marks[t]) for t in types if t != "-"]
    h += [plt.Line2D([], [], marker="o", ls="", mfc="none", mec="k"),
          plt.Line2D([], [], marker="x", ls="", color="r"),
          plt.Line2D([], [], color="k"), plt.Line2D([], [], color="m", ls="--")]
    axes[1].legend(h, [f"stable {t}" for t in types if t != "-"] +
                   ["unstable only", "no period-one orbit", "V = omega/(1-omega^2): N grazes",
                    "omega = 1/n: a family"], fontsize=7, loc="upper right", framealpha=0.9)
    axes[1].set_title("(b) isolated period-one orbits the oracle finds (N: neutral)")
    w = np.linspace(0.3, 0.95, 400)
    for ax in axes:
        ax.plot(w, w / (1 - w * w), "k-", lw=1.2, label="grazing of the pure slip")
        for n in (2, 3):
            ax.plot([1 / n, 1 / n], [1 / n / (1 - 1 / n ** 2), 1.5], "m--", lw=1.2)
        ax.set_xlim(0.3, 0.95)
        ax.set_ylim(0.02, 1.5)
        ax.set_xlabel("omega")
    axes[0].set_ylabel("V")
    fig.suptitle(f"friction_belt, F = {d['F']}: x'' + x = cos(omega t) - F sgn(x' - V)")
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=110)


if __name__ == "__main__":
    if "--compute" in sys.argv:
        compute()
    draw()
