"""A claim of the paper, what we compute, an independent check, and the verdict.

The verdict is a function of two comparisons and of nothing else: ours against
the paper (to the paper's printed precision) and ours against the independent
check (the closed-form oracle, to a stated tolerance). It cannot be set by hand:
``Claim.verdict`` is computed from the two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum


class VsPaper(Enum):
    """Ours against the paper."""
    MATCHES = "matches"          # to the paper's printed precision
    DIFFERS = "differs"          # beyond it
    MISPRINT = "misprint"        # differs, and the printed value is impossible (eq. 18)


class VsCheck(Enum):
    """Ours against the independent check."""
    AGREES = "agrees"            # within the stated tolerance
    DISAGREES = "disagrees"
    NONE = "none"                # no independent computation exists, or it failed


class Verdict(Enum):
    AGREES = "agrees"
    DIFFERS_FROM_PAPER = "differs from paper"
    PAPER_MISPRINT = "paper misprint"
    CHECK_DISAGREES = "CHECK DISAGREES"
    UNCHECKED = "unchecked"


def verdict(vs_paper: VsPaper, vs_check: VsCheck) -> Verdict:
    """The verdict of a claim. Without a check nothing is confirmed; a check that
    disagrees with ours overrides whatever the paper says."""
    if not isinstance(vs_paper, VsPaper) or not isinstance(vs_check, VsCheck):
        raise TypeError(f"verdict needs a VsPaper and a VsCheck, got {vs_paper!r}, {vs_check!r}")
    if vs_check is VsCheck.NONE:
        return Verdict.UNCHECKED
    if vs_check is VsCheck.DISAGREES:
        return Verdict.CHECK_DISAGREES
    return {VsPaper.MATCHES: Verdict.AGREES, VsPaper.DIFFERS: Verdict.DIFFERS_FROM_PAPER,
            VsPaper.MISPRINT: Verdict.PAPER_MISPRINT}[vs_paper]


@dataclass(frozen=True)
class Claim:
    claim: str               # the paper's statement, short
    paper: str               # the paper's value, as printed
    ours: str                # what our run outputs give
    check: str               # the independent computation and its result
    vs_paper: VsPaper
    vs_check: VsCheck
    tolerance: str           # how close ours and the check must be
    note: str = ""

    @property
    def verdict(self) -> Verdict:
        return verdict(self.vs_paper, self.vs_check)

    def as_dict(self) -> dict:
        return {"claim": self.claim, "paper": self.paper, "ours": self.ours,
                "check": self.check, "verdict": self.verdict.value,
                "vs_paper": self.vs_paper.value, "vs_check": self.vs_check.value,
                "tolerance": self.tolerance, "note": self.note}


def agrees(ok: bool) -> VsCheck:
    return VsCheck.AGREES if ok else VsCheck.DISAGREES


def matches(ok: bool) -> VsPaper:
    return VsPaper.MATCHES if ok else VsPaper.DIFFERS


def printed_precision(printed: str) -> float:
    """Half a unit of the last printed digit: "0.7239" -> 5e-5."""
    s = printed.strip().lstrip("+-")
    decimals = len(s.split(".")[1]) if "." in s else 0
    return 0.5 * 10.0 ** -decimals


def numeric_claim(claim: str, printed: str, ours: float, check: float | None, tol: float,
                  check_text: str, note: str = "", digits: int = 7) -> Claim:
    """A number printed by the paper, ours, and the oracle's value (None: no check).

    "differs from paper" must mean that ours is confirmed beyond the paper's
    precision, so the check's tolerance has to be finer than that precision.
    """
    half = printed_precision(printed)
    if not tol < half:
        raise ValueError(f"{claim}: check tolerance {tol:g} is not finer than the paper's "
                         f"printed precision {half:g}")
    vs_paper = matches(math.isfinite(ours) and abs(ours - float(printed)) <= half)
    if check is None or not math.isfinite(check):
        vs_check = VsCheck.NONE
    else:
        vs_check = agrees(math.isfinite(ours) and abs(ours - check) <= tol)
        check_text = f"{check_text}: {check:.{digits}f} (ours - check = {ours - check:.1e})"
    return Claim(claim, printed, f"{ours:.{digits}f}", check_text, vs_paper, vs_check,
                 f"|ours - check| <= {tol:g}; paper: +-{half:g}", note)
