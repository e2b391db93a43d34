"""Command line: ``vdbvp orbit``, ``vdbvp run FILE.yaml``, ``vdbvp systems``, ``vdbvp reproduce``.

Every user error ends with one line on stderr and exit code 2, no traceback.
Every size, count and path is bounded or checked before any work.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from pathlib import Path

from .. import __version__
from ..core.collocation import Collocation
from ..errors import VdbvpError
from ..expressions import ExpressionError, parse_number

MAX_NTST = 400
MAX_PERIODS = 100
MAX_WORKERS = 4 * (os.cpu_count() or 1)
VDS_SHORTHANDS = ("eps", "alpha", "phi")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, instead of usage + message
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


# ------------------------------------------------------------ argument types
def _number(text: str):
    try:
        return parse_number(text)
    except ExpressionError as exc:
        raise argparse.ArgumentTypeError(str(exc))


def _whole(lo: int, hi: int):
    def convert(text: str) -> int:
        try:
            n = int(text) if len(text) <= 12 else None
        except ValueError:
            n = None
        if n is None:
            raise argparse.ArgumentTypeError(f"{text[:20]!r} is not a whole number")
        if not lo <= n <= hi:
            raise argparse.ArgumentTypeError(f"{text!r} must be in {lo}..{hi}")
        return n
    return convert


def _tolerance(text: str) -> float:
    x = _number(text).value
    if not 0 < x < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be above 0 and below 1")
    return x


def _folder(text: str) -> str:
    if not text.strip() or "\0" in text:
        raise argparse.ArgumentTypeError(f"{text!r} is not a folder name")
    return text


def _param(text: str):
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or not name.isidentifier():
        raise argparse.ArgumentTypeError(f"{text[:40]!r}: write NAME=VALUE, e.g. eps=0.6")
    return name, _number(value)


# ------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vdbvp", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"vdbvp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _orbit_parser(sub)
    run = sub.add_parser("run", help="a continuation run from a YAML file",
                         description="Continue the curves of a YAML run file; writes run.json, "
                                     "one CSV per branch, an HDF5 file and the figure.")
    run.add_argument("file", help="run file, e.g. problems/fig3.yaml")
    run.add_argument("--out", metavar="DIR", type=_folder,
                     help="output folder (default runs/<problem>/)")
    run.add_argument("--quiet", action="store_true", help="no progress display")
    _engine_options(run)
    run.add_argument("--force", action="store_true",
                     help="replace the results of a previous run in the output folder")
    run.add_argument("--resume", action="store_true",
                     help="finish an interrupted or failed run in the output folder")
    run.add_argument("--format", choices=["png", "pdf", "svg"], default="png",
                     help="figure format: pdf or svg are written beside the PNG (default png)")
    run.set_defaults(func=_cmd_run)
    sysp = sub.add_parser("systems", help="the built-in systems and their parameters",
                          description="List the built-in hybrid systems: parameters with "
                                      "domains, states and modes.")
    sysp.add_argument("--json", action="store_true", help="print them as one JSON list")
    sysp.set_defaults(func=_cmd_systems)
    rep = sub.add_parser("reproduce", help="the paper's run files and the claims report",
                         description="Run the paper's run files in problems/ (fig2 to fig10) "
                                     "and write the table of its claims.")
    rep.add_argument("--out", metavar="DIR", type=_folder, default="runs/reproduce",
                     help="output folder (default runs/reproduce)")
    _engine_options(rep)
    rep.add_argument("--report", metavar="FILE.md", help="also write the report here "
                     "(the committed one is docs/reproduction.md)")
    rep.set_defaults(func=_cmd_reproduce)
    return parser


def _engine_options(p) -> None:
    p.add_argument("--scheduler", metavar="ADDRESS", type=_address,
                   help="run the parallel parts on the Dask cluster of this scheduler, "
                        "e.g. tcp://host:8786 (started with 'dask scheduler')")
    p.add_argument("--workers", type=_whole(1, MAX_WORKERS), metavar="N",
                   help=f"run the parallel parts on a local Dask cluster of N worker "
                        f"processes (at most {MAX_WORKERS}); with neither option: serial")


def _address(text: str) -> str:
    if not text.strip() or len(text) > 500 or any(c.isspace() for c in text):
        raise argparse.ArgumentTypeError(f"{text[:40]!r} is not a scheduler address "
                                         "(e.g. tcp://host:8786)")
    return text


def _engine(args):
    """The engine of --scheduler/--workers; a scheduler is reached now (before any
    folder is made), a local cluster starts when the first tasks come."""
    from .engine import make_engine
    return make_engine(args.scheduler, args.workers)


def _orbit_parser(sub) -> None:
    orb = sub.add_parser("orbit", help="periodic orbit of a system at a parameter point",
                         description="Periodic orbit of a hybrid system at a parameter point "
                                     "(default: the vibration-driven system of Li & Jiang 2018).")
    orb.add_argument("--system", metavar="NAME|MODULE:ATTR",
                     help="built-in system (see 'vdbvp systems'; default vds) or an import "
                          "path such as mymodel:make_system")
    orb.add_argument("--param", type=_param, action="append", metavar="NAME=VALUE",
                     help="a parameter value (repeat for each); values may be expressions "
                          "such as 2*pi/3")
    orb.add_argument("--eps", type=_number, help="vds: friction ratio, in (0, 1)")
    orb.add_argument("--alpha", type=_number, help="vds: normal-force modulation, in [0, 1]")
    orb.add_argument("--phi", type=_number,
                     help="vds: phase shift; numbers or expressions such as 2*pi/3")
    orb.add_argument("--json", action="store_true", help="print the orbit as one JSON object")
    orb.add_argument("--plot", metavar="FILE.png|.pdf|.svg",
                     help="draw v(t) (and x(t) with --periods); the suffix gives the format")
    orb.add_argument("--periods", type=_whole(1, MAX_PERIODS), metavar="N",
                     help=f"also draw the displacement x(t) over N periods (N <= {MAX_PERIODS})")
    orb.add_argument("--method", choices=["simulation", "collocation"], default="simulation",
                     help="exact event-driven simulation, or the collocation BVP of the "
                          "simulated signature solved by IPOPT")
    orb.add_argument("--ntst", type=_whole(1, MAX_NTST), default=Collocation.ntst,
                     help=f"collocation: mesh intervals per segment, 1..{MAX_NTST} "
                          f"(default {Collocation.ntst})")
    orb.add_argument("--ncol", type=_whole(2, 7), default=Collocation.ncol,
                     help=f"collocation: Gauss points per interval, 2..7 (default {Collocation.ncol})")
    orb.add_argument("--tol", type=_tolerance, default=Collocation.tol,
                     help=f"collocation: error tolerance of the mesh (default {Collocation.tol:g})")
    orb.set_defaults(func=_cmd_orbit)


# ----------------------------------------------------------------- commands
def _cmd_reproduce(args) -> int:
    from pathlib import Path

    from ..audit.claims import Verdict
    from ..audit.reproduce import reproduce, summary
    from .outdir import check_path
    check_path(args.out)
    if args.report:
        _check_file_target(args.report, ".md", "--report")
    with _engine(args) as engine:
        res = reproduce(Path(args.out), args.workers or 1,
                        Path(args.report) if args.report else None, engine=engine)
        how = _engine_text(engine.describe())
    for r in res.claims:
        print(f"{r.verdict.value:18s} {r.claim}: paper {r.paper}, ours {r.ours}")
    print(f"{summary(res.claims)}; wrote {args.out}/reproduction.md in "
          f"{res.times['_total']:.1f} s ({how})")
    bad = sum(r.verdict is Verdict.CHECK_DISAGREES for r in res.claims)
    if bad:   # the table is written; the exit status says that it is not all confirmed
        print(f"vdbvp: {bad} claim(s) where the independent check disagrees with ours",
              file=sys.stderr)
        return 1
    return 0


def _engine_text(d: dict) -> str:
    return {"serial": "serial", "dask-local": f"local Dask cluster of {d.get('workers')} "
            "workers", "dask": f"Dask cluster at {d.get('scheduler')}"}.get(d["kind"], d["kind"])


def _cmd_run(args) -> None:
    from .runs import run_file
    with _engine(args) as engine:
        rec = run_file(args.file, args.out, quiet=args.quiet, engine=engine,
                       force=args.force, resume=args.resume,
                       formats=tuple(dict.fromkeys(("png", args.format))))
    out = args.out or f"runs/{rec['problem']}"
    for o in rec.get("orbits", []):
        print(f"{o['name']:4s} {o['orbit_type']}: {{{', '.join(o['signature'])}}}  "
              + "  ".join(f"{k} {v:.10g}" for k, v in o["outputs"].items()))
    for s in rec.get("surfaces", []):
        print(f"surface {s['name']:6s} {s['kind']:18s} in {len(s['slices'])} slices, "
              f"{s['points']} points")
    if "codim2" in rec:
        print(f"{len(rec['codim2'])} curves of codimension-two points; {len(rec['slices'])} "
              f"slices in {rec['slices'][0]['dir']} ... {rec['slices'][-1]['dir']}")
    panels = rec.get("panel_records")
    for panel in panels or ([] if "sweep" in rec else [rec]):
        if panels:
            print(f"[{panel['problem']}]")
        _summary(panel)
    print(f"wrote {out}/run.json, {rec['figure']} in {rec['wall_time']:.1f} s")


def _summary(rec: dict) -> None:
    for br in rec.get("branches", []):
        print(f"{br['name']:6s} {br['points']:4d} points  {br['wall_time']:6.1f} s  "
              f"{1e3 * br['time_per_step']:6.1f} ms/step  ends: {' | '.join(br['stopped'])}")
    for fam in rec.get("families", []):
        switches = ", ".join(f"{w['type']} at {fam['parameter']} = {w[fam['parameter']]:.10g}"
                             for w in fam["switches"]) or "none"
        print(f"{fam['name']:6s} {fam['points']:4d} points  {fam['wall_time']:6.1f} s  "
              f"{len(fam['pieces'])} signatures; switches: {switches}; "
              f"failures: {len(fam['failures'])}")
        for f in fam["failures"]:
            print(f"  failure: {f['error']}")
    if "discovery" in rec:
        d = rec["discovery"]
        print(f"discovery: {len(rec['branches'])} curves from {d['walks_tried']} walks; "
              f"{len(d['regions'])} regions; unexplained type changes on the "
              f"{d['verify'][0]}x{d['verify'][1]} grid: {len(d['unexplained'])}")
    for sense, o in rec.get("optimum", {}).items():
        where = ", ".join(f"{k} = {v:.10g}" for k, v in o["parameters"].items())
        print(f"{sense} {o['objective']}: {o['value']:.10g} at {where}, {o['orbit_type']} "
              f"{{{', '.join(o['signature'])}}}, IPOPT {o['ipopt']['status']} "
              f"({o['ipopt']['iterations']} iterations); "
              + ("a true optimum" if o["true_optimum"] else f"NOT confirmed: {o['verdict']}"))


def _cmd_systems(args) -> None:
    from ..systems import builtin
    infos = builtin()
    if args.json:
        print(json.dumps([i.as_dict() for i in infos], indent=2))
        return
    for info in infos:
        print(f"{info.name}: {info.description}")
        for v in info.parameters:
            print(f"  parameter {v.name:8s} {v.domain:34s} {v.description}")
        print(f"  states: {', '.join(v.name for v in info.states)}")
        print(f"  modes:  {', '.join(info.modes)}")


def _cmd_orbit(args) -> None:
    from ..core.simulate import periodic_orbit
    ref, system, params = orbit_parameters(args)
    if args.plot:
        _check_file_target(args.plot, (".png", ".pdf", ".svg"), "--plot")
    settings = Collocation(ntst=args.ntst, ncol=args.ncol, tol=args.tol,
                           max_ntst=min(MAX_NTST, max(args.ntst, Collocation.max_ntst)))
    orbit = periodic_orbit(system, params)
    if args.method == "collocation":
        from ..core.bvp import solve_orbit
        orbit = solve_orbit(system, params, settings=settings, guess=orbit)
    if args.plot:
        from .plot import plot_orbit
        plot_orbit(orbit, args.plot, periods=args.periods)
    from ..core.floquet import floquet
    fl = floquet(orbit)               # a failure is status failed and stable null, said
    if args.json:                     # "system": the reference given
        print(json.dumps({**orbit.as_dict(), **fl.as_json(), "system": ref}, indent=2))
        return
    point = " ".join(f"{k}={v:.6g}" for k, v in params.items())
    print(f"{ref} {point}: {orbit.orbit_type} {{{', '.join(orbit.signature)}}}, "
          + ", ".join(f"{k.replace('_', ' ')} {v:.10g}" for k, v in orbit.outputs.items()))
    for s in orbit.segments:
        print(f"  {s.triplet or '?':4s} {s.mode:9s} t = {s.t_start:.12f} .. {s.t_end:.12f}")
    if fl.ok:
        mus = ", ".join(f"{m.real:.10g}" + (f"{m.imag:+.10g}i" if m.imag else "")
                        for m in fl.multipliers) or "none"
        print(f"  Floquet multipliers: {mus}; {'stable' if fl.stable else 'not stable'}")
    else:
        print(f"  Floquet multipliers unknown: {fl.message}")


def orbit_parameters(args):
    """(reference, system, {name: float}) of ``vdbvp orbit``'s arguments, checked."""
    from ..core.model import Periodic
    from ..systems import resolve
    ref = args.system or "vds"
    system = resolve(ref, base_dir=Path.cwd())
    names = system.parameter_names
    given = {k: getattr(args, k) for k in VDS_SHORTHANDS if getattr(args, k) is not None}
    if given and ref != "vds":
        raise VdbvpError(f"--{'/--'.join(given)}: shorthands for the vds system only; for "
                         f"{ref} give --param NAME=VALUE (parameters: {', '.join(names)})")
    for name, value in args.param or []:
        if name in given:
            raise VdbvpError(f"parameter {name} is given twice")
        given[name] = value
    for name in given:
        if name not in names:
            raise VdbvpError(f"unknown parameter {name!r} for {ref} "
                             f"(parameters: {', '.join(names)})")
    missing = [n for n in names if n not in given]
    if missing:
        how = " or ".join([f"--{missing[0]}"] * (ref == "vds") + [f"--param {missing[0]}=VALUE"])
        raise VdbvpError(f"missing parameter{'s' * (len(missing) > 1)} {', '.join(missing)} "
                         f"for {ref} (parameters: {', '.join(names)}); give {how}")
    params = {}
    for v in system.parameters:
        num = given[v.name]
        params[v.name] = num.reduced(v.domain.period) if isinstance(v.domain, Periodic) \
            else num.value
    system.parameter_vector(params)        # domain errors before any work
    return ref, system, params


def _check_file_target(path: str, suffix: str, what: str) -> None:
    """A file the command will write: right suffix, in an existing writable folder."""
    p = Path(path)
    if not path.lower().endswith(suffix):      # one suffix or a tuple of them
        ends = suffix if isinstance(suffix, str) else ", ".join(suffix[:-1]) + " or " + suffix[-1]
        raise VdbvpError(f"{what} {path}: the file name must end in {ends}")
    if p.is_dir():
        raise VdbvpError(f"{what} {path}: is a folder; give a file name")
    parent = p.parent
    if not parent.is_dir():
        raise VdbvpError(f"{what} {path}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise VdbvpError(f"{what} {path}: cannot write there (no permission or read-only)")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _terminate_as_interrupt()
    try:
        rc = args.func(args)
    except VdbvpError as exc:
        print(f"vdbvp: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vdbvp: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:             # the reader went away (``| head``): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    return rc if isinstance(rc, int) else 0


def _terminate_as_interrupt() -> None:
    """SIGTERM (a batch system's stop, ``kill``) ends a run as Ctrl-C does: complete
    files, run.json ``status: interrupted``, exit 130.

    Both are raised as KeyboardInterrupt, but not while Python runs CasADi's own
    wrapper code: SWIG calls some of it (``DM_from_array``, ``shape``) to match
    arguments and discards what it raises, so an interrupt raised there was lost
    (building the collocation equations: test_interrupt's signal, sent as the first
    curve is written, landed there one run in six once the start orbit's simulation
    had become fast, and the run went on to the end). There the signal is
    sent again 10 ms later (from a timer: sent at once, it would be taken right here),
    until it lands in our code; a CasADi call that checks for signals (IPOPT)
    finishes first."""
    def stop(signum, frame):
        if frame is not None and frame.f_globals.get("__name__", "").startswith("casadi"):
            again = threading.Timer(0.01, os.kill, (os.getpid(), signum))
            again.daemon = True
            again.start()
            return
        raise KeyboardInterrupt
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, stop)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, stop)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())
