"""Restarting from saved points, as COCO's restart constructors do."""

from __future__ import annotations

import numpy as np

from .bvp import BVPSolution, DiscreteBVP, SignatureProblem, discretize
from .collocation import Collocation, SegmentMesh
from ..errors import VdbvpError


class RestartError(VdbvpError):
    pass


def load_solution(h5_path, branch: str, step: int, settings: Collocation | None = None):
    """A saved point of a run as a BVPSolution (restart, as COCO's ``coll_read_solution``).

    ``step`` is the row of the branch's CSV (labelled points are listed with
    their step in run.json). The solution can start another continuation, e.g.
    with another condition: ``Continuation(sol.bvp.problem, ..., meshes=sol.bvp.meshes)``.
    """
    import h5py

    try:
        f = h5py.File(h5_path, "r")
    except (OSError, ValueError) as exc:      # missing, unreadable or not HDF5
        why = "no such file" if isinstance(exc, FileNotFoundError) else \
            (str(exc).splitlines() or ["not an HDF5 file"])[0]
        raise RestartError(f"{h5_path}: cannot read the saved run ({why})") from None
    with f:
        if branch not in f:
            raise RestartError(f"{h5_path}: no branch {branch!r} (branches: {', '.join(f)})")
        g = f[branch]
        system = _system(f, h5_path)
        rows = g["w"].shape[0]
        if not 0 <= step < rows:
            raise RestartError(f"{h5_path}: branch {branch} has steps 0..{rows - 1}, not {step}")
        sig = g.attrs["signature"].split(",")
        splits = [int(s) for s in g.attrs["splits"].split(",") if s]
        ncol = int(g.attrs["ncol"])
        meshes = []
        i = 0
        while f"mesh{i}" in g:
            meshes.append(SegmentMesh(len(system.states), g[f"mesh{i}"][()], ncol))
            i += 1
        w, p = g["w"][step], g["params"][step]
    problem = SignatureProblem(system, sig, splits)
    settings = settings or Collocation(ntst=meshes[0].ntst, ncol=ncol, adapt=False)
    bvp = DiscreteBVP(problem, settings, meshes)
    return BVPSolution(bvp, np.asarray(w), np.asarray(p))


def _system(f, h5_path):
    """The system the file records (its reference: a built-in name or an import path)."""
    from ..systems import resolve          # systems import core; resolve only when reading
    ref = f.attrs.get("system_ref", f.attrs.get("system"))
    if ref is None:
        raise RestartError(f"{h5_path}: the file does not record its system")
    try:
        return resolve(str(ref))
    except VdbvpError as exc:
        raise RestartError(f"{h5_path}: {exc}") from None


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
            shift = bvp.period                       # rotated past the end: next period

        def state(tau, s=s, shift=shift):
            y = np.array(s.states(s.t_start + tau * s.duration)[:n])
            y[k] += shift
            return y
        pieces.append((state, s.duration))
    return bvp.solve(sol.params, bvp.pack(pieces))
