"""``vdbvp reproduce``: the paper's run files in problems/, then the table of its claims.

Each row (a ``Claim``, see claims.py): the claim, the paper's value, ours (from the
run outputs), an independent check (the closed-form oracle vds_oracle.py, which
shares no code with the solvers) with its tolerance, and the verdict that follows
from the two comparisons. The claims are computed per figure (figures.CLAIMS).
"""

from __future__ import annotations

import contextlib
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from ..errors import VdbvpError
from ..io import write_json, write_text
from . import figures
from .claims import Claim, Verdict, VsCheck, VsPaper
from .run_output import RunOutputError


def _one(path):
    """A task: one run file into a fresh temporary folder; its files come back as
    bytes ({relative path: bytes}) for the caller to write (a retried task cannot
    leave a half-written folder behind)."""
    import tempfile

    from ..app.runs import run_file
    t = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="vdbvp-reproduce-") as tmp:
        run_file(path, Path(tmp) / "out", quiet=True)
        files = {str(f.relative_to(Path(tmp) / "out")): f.read_bytes()
                 for f in sorted((Path(tmp) / "out").rglob("*")) if f.is_file()}
    return files, time.perf_counter() - t


# the paper's figures: the run files the claims read (the other files in problems/ are
# the toolkit's own examples, run by the tests)
PAPER_RUNS = ("fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10")
# seconds of one task (a panel, or the whole file) measured with --workers 2
# (2026-12-13, docs/reproduction.md): the tasks go to the engine longest first, so that
# the workers finish together; only the order matters
TASK_SECONDS = {"fig5": 10.7, "fig3": 9.2, "fig4": 8.6, "fig10": 8.4, "fig7": 8.2,
                "fig6": 7.3, "fig8": 6.1, "fig9": 5.4, "fig2": 1.5}


def _task(item):
    """A task of the reproduction: ``(fn, argument)``, a file's task (_one for a whole
    file, runs.plane_task for a panel)."""
    fn, arg = item
    return fn(arg)


class _Whole:
    """A run file computed whole in one task (_one), written when it arrives."""

    def __init__(self, path: Path, out: Path):
        self.stem, self.path, self.out, self.seconds = path.stem, path, out, 0.0
        self.items, self.names = [(_one, path)], [f"run {path.name}"]

    def arrived(self, k: int, result) -> None:
        from ..app.outdir import OutputFolder
        from ..io import atomic_path
        data, self.seconds = result
        with OutputFolder.open(self.out, force=True) as folder:   # regenerated
            for rel, blob in data.items():
                (folder.path / rel).parent.mkdir(parents=True, exist_ok=True)
                with atomic_path(folder.path / rel) as tmp:
                    tmp.write_bytes(blob)

    def stopped(self, exc) -> None:
        """Nothing to say: the last reproduction's files stay until these arrive."""


class _Panels:
    """A run file of panels (runs.PanelRun), a task per panel: its folder is open from
    the start, each panel is written as it arrives, the figure of all panels after the
    last. ``seconds``: the panels' tasks and their writing here."""

    def __init__(self, path: Path, cfg, folder, engine):
        from ..app.runs import PanelRun, plane_task
        self.stem, self.seconds = path.stem, 0.0
        self.run = PanelRun(cfg, folder, engine, ("png",))
        try:
            self.run.start()
        except BaseException as exc:
            self.run.stopped(exc)
            raise
        self.items = [(plane_task, job) for job in self.run.jobs]
        self.names = [f"{path.name} {name}" for name in self.run.names]
        self.left = len(self.items)

    def arrived(self, k: int, result) -> None:
        t = time.perf_counter()
        self.run.arrived(k, result)
        self.left -= 1
        if not self.left:
            self.run.finish()
        self.seconds += result.seconds + time.perf_counter() - t

    def stopped(self, exc) -> None:
        self.run.stopped(exc)


def _file_run(path: Path, out: Path, engine, stack):
    """How ``vdbvp reproduce`` runs a file: a panels file a task per panel (into its
    folder, opened and locked on ``stack``), any other file whole."""
    from ..app.config import load_run
    from ..app.outdir import OutputFolder
    cfg = load_run(path)
    if not cfg.panels:
        return _Whole(path, out)
    folder = stack.enter_context(OutputFolder.open(out, force=True))     # regenerated
    return _Panels(path, cfg, folder, engine)


def run_all(problems: Path, out: Path, engine, names: tuple = PAPER_RUNS,
            written=None) -> dict:
    """The run files ``names`` of ``problems`` into ``out/<stem>`` (a reproduction
    replaces the last), as one map of ``engine``: a task per panel of a panels file,
    one per other file, longest first (TASK_SECONDS); each file is written as its
    tasks arrive, then ``written(stem)`` is called. Returns the seconds of each file's
    tasks (for a panels file, with the writing of its panels here)."""
    files = [problems / f"{name}.yaml" for name in names]
    missing = [f.name for f in files if not f.exists()]
    if missing:
        raise VdbvpError(f"{problems}: the paper's run files {', '.join(missing)} are missing")
    runs = []
    with contextlib.ExitStack() as stack:
        try:
            for f in files:
                runs.append(_file_run(f, out / f.stem, engine, stack))
            tasks = sorted(((r, k) for r in runs for k in range(len(r.items))),
                           key=lambda t: -TASK_SECONDS.get(t[0].stem, 0.0))
            left = {r.stem: len(r.items) for r in runs}

            def arrived(j, result):
                r, k = tasks[j]
                r.arrived(k, result)
                left[r.stem] -= 1
                if not left[r.stem] and written:
                    written(r.stem)
            engine.map(_task, [r.items[k] for r, k in tasks], [r.names[k] for r, k in tasks],
                       arrived)
        except BaseException as exc:
            for r in runs:
                r.stopped(exc)
            raise
    return {r.stem: r.seconds for r in runs}


def claims(out: Path, workers: int = 1) -> list:
    """Every claim row; a figure whose outputs cannot be read gives one unchecked row
    that says why, and the other figures go on."""
    return [row for fig in figures.CLAIMS for row in _figure_claims(fig, out, workers)]


def _figure_claims(fig, out: Path, workers: int) -> list:
    try:
        return fig(Path(out), workers)
    except RunOutputError as e:
        return [Claim(f"{fig.__name__}: its run outputs", "-", "unreadable", "-",
                      VsPaper.DIFFERS, VsCheck.NONE, "-", str(e))]


class _EarlyClaims:
    """The claims of a figure computed here, in one process, as soon as the runs it
    reads are written, while the workers go on with the others; ``rows()`` computes
    the rest (with ``workers``) and gives them all in the order of figures.CLAIMS."""

    def __init__(self, out: Path, workers: int):
        self.out, self.workers, self.written, self.done = out, workers, set(), {}
        self.seconds = 0.0

    def written_run(self, stem: str) -> None:
        self.written.add(stem)
        for fig in figures.CLAIMS:
            if fig not in self.done and set(figures.READS[fig]) <= self.written:
                self._compute(fig, 1)

    def _compute(self, fig, workers: int) -> None:
        t = time.perf_counter()
        self.done[fig] = _figure_claims(fig, self.out, workers)
        self.seconds += time.perf_counter() - t

    def rows(self) -> list:
        for fig in figures.CLAIMS:
            if fig not in self.done:
                self._compute(fig, self.workers)
        return [row for fig in figures.CLAIMS for row in self.done[fig]]


def counts(rows: list) -> Counter:
    return Counter(r.verdict for r in rows)


def summary(rows: list) -> str:
    c = counts(rows)
    return f"{len(rows)} claims: " + ", ".join(f"{c[v]} {v.value}" for v in Verdict)


LEGEND = """Verdicts: **agrees**: ours matches the paper (to its printed precision) and the
independent check (to the stated tolerance). **differs from paper**: ours is confirmed by
the check beyond the paper's precision, and the paper's value is not ours. **paper
misprint**: the printed value is impossible (eq. 18) and the check confirms ours.
**CHECK DISAGREES**: the independent check does not confirm ours. **unchecked**: no
independent computation was possible."""


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|")


def report(rows: list, times: dict, workers: int, machine: str) -> str:
    lines = ["# Reproduction of Li & Jiang (2018)", "",
             "Generated by `vdbvp reproduce --report docs/reproduction.md`; do not edit by hand.",
             "", summary(rows) + ".", "", LEGEND, "",
             "| claim | paper | ours | independent check (tolerance) | verdict |",
             "|---|---|---|---|---|"]
    for r in rows:
        v = r.verdict.value + (f" ({r.note})" if r.note and r.verdict is not Verdict.AGREES
                               else "")
        lines.append(f"| {_cell(r.claim)} | {_cell(r.paper)} | {_cell(r.ours)} | "
                     f"{_cell(r.check)} ({_cell(r.tolerance)}) | {_cell(v)} |")
    lines += ["", f"Run times with {workers} worker(s) on {machine}:", ""]
    lines += [f"- {k}: {v:.1f} s" for k, v in sorted(times.items()) if not k.startswith("_")]
    lines.append(f"- the claims and their checks (each started once its runs were written, "
                 f"beside the runs still going): {times.get('_claims', float('nan')):.1f} s")
    lines.append(f"- total wall time: {times.get('_total', float('nan')):.1f} s")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Reproduction:
    claims: list             # Claim rows
    times: dict              # seconds per run file, "_claims" and "_total"
    workers: int


def reproduce(out: Path, workers: int, report_path: Path | None = None,
              root: Path | None = None, engine=None) -> Reproduction:
    from ..app.provenance import machine
    root = root or Path.cwd()
    problems = root / "problems"
    if not problems.is_dir():
        raise VdbvpError(f"no problems/ folder in {root}; run vdbvp reproduce from the "
                         "repository root")
    if Path(out).exists() and not Path(out).is_dir():
        raise VdbvpError(f"--out {out}: is a file, not a folder")
    t0 = time.perf_counter()
    from ..app.engine import SerialEngine
    early = _EarlyClaims(Path(out), workers)
    times = run_all(problems, Path(out), engine or SerialEngine(), written=early.written_run)
    rows = early.rows()
    times["_claims"] = early.seconds
    times["_total"] = time.perf_counter() - t0
    text = report(rows, times, workers, machine())
    write_text(Path(out) / "reproduction.md", text)
    write_json(Path(out) / "reproduction.json", {"claims": [r.as_dict() for r in rows],
                                                 "times": times, "workers": workers})
    if report_path:
        write_text(report_path, text)
    return Reproduction(rows, times, workers)
