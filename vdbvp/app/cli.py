"""Command line: ``vdbvp orbit ...`` (and later ``vdbvp run FILE.yaml``).

Every user error ends with one line on stderr and exit code 2, no traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from .. import __version__
from ..core.collocation import Collocation
from ..errors import VdbvpError
from ..expressions import evaluate


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, instead of usage + message
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _number(text: str) -> float:
    try:
        return evaluate(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc))


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number")
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return n


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vdbvp", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"vdbvp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    orb = sub.add_parser("orbit", help="periodic orbit of the vibration-driven system at a point",
                         description="Periodic stick-slip orbit of the vibration-driven system "
                                     "(Li & Jiang 2018) at (eps, alpha, phi).")
    orb.add_argument("--eps", type=_number, required=True, help="friction ratio, in (0, 1)")
    orb.add_argument("--alpha", type=_number, required=True,
                     help="normal-force modulation, in [0, 1]")
    orb.add_argument("--phi", type=_number, required=True,
                     help="phase shift; numbers or expressions such as 2*pi/3")
    orb.add_argument("--json", action="store_true", help="print the orbit as one JSON object")
    orb.add_argument("--plot", metavar="FILE.png", help="draw v(t) (and x(t) with --periods)")
    orb.add_argument("--periods", type=_positive_int, metavar="N",
                     help="also draw the displacement x(t) over N periods")
    orb.add_argument("--method", choices=["simulation", "collocation"], default="simulation",
                     help="exact event-driven simulation, or the collocation BVP of the "
                          "simulated signature solved by IPOPT")
    orb.add_argument("--ntst", type=_positive_int, default=Collocation.ntst,
                     help=f"collocation: mesh intervals per segment (default {Collocation.ntst})")
    orb.add_argument("--ncol", type=_positive_int, default=Collocation.ncol,
                     help=f"collocation: Gauss points per interval, 2..7 (default {Collocation.ncol})")
    orb.add_argument("--tol", type=_number, default=Collocation.tol,
                     help=f"collocation: error tolerance of the mesh (default {Collocation.tol:g})")
    orb.set_defaults(func=_cmd_orbit)
    run = sub.add_parser("run", help="a continuation run from a YAML file",
                         description="Continue the curves of a YAML run file; writes run.json, "
                                     "one CSV per branch, an HDF5 file and the figure.")
    run.add_argument("file", help="run file, e.g. problems/fig3.yaml")
    run.add_argument("--out", metavar="DIR", help="output folder (default runs/<problem>/)")
    run.add_argument("--quiet", action="store_true", help="no progress display")
    run.add_argument("--workers", type=_positive_int, default=1,
                     help="processes for the type grids of a discover run (default 1)")
    run.set_defaults(func=_cmd_run)
    rep = sub.add_parser("reproduce", help="every run file in problems/ and the claims report",
                         description="Run every file in problems/ (in parallel processes) and "
                                     "write the table of the paper's claims.")
    rep.add_argument("--out", metavar="DIR", default="runs/reproduce",
                     help="output folder (default runs/reproduce)")
    rep.add_argument("--workers", type=_positive_int, default=os.cpu_count() or 1,
                     help="processes (default: the number of cores)")
    rep.add_argument("--report", metavar="FILE.md", help="also write the report here "
                     "(the committed one is docs/reproduction.md)")
    rep.set_defaults(func=_cmd_reproduce)
    return parser


def _cmd_reproduce(args) -> int:
    from pathlib import Path

    from ..audit.claims import Verdict
    from ..audit.reproduce import reproduce, summary
    res = reproduce(Path(args.out), args.workers, Path(args.report) if args.report else None)
    for r in res.claims:
        print(f"{r.verdict.value:18s} {r.claim}: paper {r.paper}, ours {r.ours}")
    print(f"{summary(res.claims)}; wrote {args.out}/reproduction.md in "
          f"{res.times['_total']:.1f} s with {args.workers} worker(s)")
    bad = sum(r.verdict is Verdict.CHECK_DISAGREES for r in res.claims)
    if bad:   # the table is written; the exit status says that it is not all confirmed
        print(f"vdbvp: {bad} claim(s) where the independent check disagrees with ours",
              file=sys.stderr)
        return 1
    return 0


def _cmd_run(args) -> None:
    from .runs import run_file
    rec = run_file(args.file, args.out, quiet=args.quiet, workers=args.workers)
    out = args.out or f"runs/{rec['problem']}"
    for o in rec.get("orbits", []):
        print(f"{o['name']:4s} {o['orbit_type']}: {{{', '.join(o['signature'])}}}  "
              f"mean velocity {o['mean_velocity']:.10f}")
    panels = rec.get("panel_records")
    for panel in panels or [rec]:
        if panels:
            print(f"[{panel['problem']}]")
        _summary(panel)
    print(f"wrote {out}/run.json, {rec['figure']} in {rec['wall_time']:.1f} s")


def _summary(rec: dict) -> None:
    for br in rec.get("branches", []):
        print(f"{br['name']:6s} {br['points']:4d} points  {br['wall_time']:6.1f} s  "
              f"{1e3 * br['time_per_step']:6.1f} ms/step  ends: {' | '.join(br['stopped'])}")
    if "discovery" in rec:
        d = rec["discovery"]
        print(f"discovery: {len(rec['branches'])} curves from {d['walks_tried']} walks; "
              f"{len(d['regions'])} regions; unexplained type changes on the "
              f"{d['verify'][0]}x{d['verify'][1]} grid: {len(d['unexplained'])}")


def _cmd_orbit(args) -> None:
    from ..core.simulate import periodic_orbit
    from ..systems import VDS

    params = {"eps": args.eps, "alpha": args.alpha, "phi": args.phi}
    VDS.parameter_vector(params)        # input errors before any work
    settings = Collocation(ntst=args.ntst, ncol=args.ncol, tol=args.tol,
                           max_ntst=max(args.ntst, Collocation.max_ntst))
    orbit = periodic_orbit(VDS, params)
    if args.method == "collocation":
        from ..core.bvp import solve_orbit
        orbit = solve_orbit(VDS, params, settings=settings, guess=orbit)
    if args.plot:
        if not args.plot.lower().endswith(".png"):
            raise VdbvpError(f"--plot {args.plot}: the file name must end in .png")
        from .plot import plot_orbit
        plot_orbit(orbit, args.plot, periods=args.periods)
    if args.json:
        print(json.dumps(orbit.as_dict(), indent=2))
    else:
        print(f"eps={args.eps:.6g} alpha={args.alpha:.6g} phi={args.phi:.6g}: "
              f"{orbit.orbit_type} {{{', '.join(orbit.signature)}}}, "
              f"mean velocity {orbit.mean_velocity:.10g}")
        for s in orbit.segments:
            print(f"  {s.triplet or '?':4s} {s.mode:9s} t = {s.t_start:.12f} .. {s.t_end:.12f}")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except VdbvpError as exc:
        print(f"vdbvp: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vdbvp: interrupted", file=sys.stderr)
        return 130
    return rc if isinstance(rc, int) else 0


if __name__ == "__main__":
    sys.exit(main())
