"""Draw docs/convergence.png: collocation error vs NTST for each NCOL, log-log.

The error is the largest difference, over all segments, of the duration, the end
state (v, t) and the integral of v between the collocation solution on a uniform
mesh and the closed-form oracle (vdbvp/audit/vds_oracle.py), at four of the paper's points
(alpha = 0.456). Dashed lines are the expected slopes h^(2 NCOL).

The test suite checks the slopes (tests/test_collocation.py::test_convergence_order)
and does not run this script. Run it from the repository root:

    python docs/make_convergence_plot.py
"""
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from test_collocation import (FIT_FLOOR, PAPER_TYPE, discretization_error,  # noqa: E402
                              fitted_order, oracle_signature, paper_point, ref)

POINTS = ("fig4a", "fig4c", "fig2", "fig4f")
NTST = [1, 2, 4, 8, 16, 32, 64, 128]
NCOLS = (2, 3, 4, 5)
COLORS = {2: "tab:blue", 3: "tab:orange", 4: "tab:green", 5: "tab:red"}


def main(out=ROOT / "docs" / "convergence.png"):
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5), sharex=True, sharey=True)
    for ax, point in zip(axes.flat, POINTS):
        p = paper_point(point)
        sig = oracle_signature(ref(*p))
        for ncol in NCOLS:
            errs = np.array([discretization_error(p, n, ncol) for n in NTST])
            errs_plot = np.maximum(errs, 1e-17)
            fit = NTST[1:], errs[1:]
            try:
                label = f"NCOL={ncol} (fitted order {fitted_order(*fit):.2f})"
            except AssertionError:
                first = next(n for n, e in zip(NTST, errs) if e < FIT_FLOOR)
                label = f"NCOL={ncol} (below the fit floor from NTST={first})"
            ax.loglog(NTST, errs_plot, "o-", color=COLORS[ncol], label=label)
            # reference slope h^(2 NCOL) through the NTST = 2 point
            n = np.array([2.0, 128.0])
            ax.loglog(n, errs[1] * (n / 2) ** (-2 * ncol), "--", color=COLORS[ncol], lw=0.8,
                      alpha=0.6)
            print(f"{point} {PAPER_TYPE[point]} NCOL={ncol}: "
                  + " ".join(f"{e:.1e}" for e in errs), flush=True)
        ax.axhline(FIT_FLOOR, color="grey", lw=0.8, ls=":")
        ax.text(1.1, FIT_FLOOR * 1.6, "slope fit floor", color="grey", fontsize=8)
        eps, alpha, phi = p
        ax.set_title(f"{PAPER_TYPE[point]} {{{', '.join(sig)}}}\n"
                     f"eps={eps:g}, alpha={alpha:g}, phi={phi / np.pi:.3g}pi ({point})",
                     fontsize=10)
        ax.set_ylim(1e-16, 1)
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    for ax in axes[-1]:
        ax.set_xlabel("NTST (mesh intervals per segment)")
        ax.set_xticks(NTST, [str(n) for n in NTST])
    for ax in axes[:, 0]:
        ax.set_ylabel("max error vs closed form\n(durations, end states, integral of v)")
    fig.suptitle("Gauss-Legendre collocation of the VDS: error vs NTST (dashed: h^(2 NCOL));\n"
                 "the floor at 1e-14..1e-12 is rounding and the solver tolerance", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
