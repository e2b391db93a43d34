"""How `vdbvp reproduce` schedules its run files (reproduce.run_all): one engine map
of a task per panel of a panels file and one per other file, each file written into
its own folder as its tasks arrive, in whatever order they arrive; and the resume
of a panels run (runs.PanelRun, shared by both). Tiny run files: two panels files
whose panels share names, and an orbit file."""
import json
import shutil
from pathlib import Path

import pytest

from conftest import assert_same_results
from vdbvp.app.engine import SerialEngine, TaskError
from vdbvp.app.runs import run_file
from vdbvp.audit import reproduce

PANELS = """\
problem: {name}
title: "a tiny panels file"
fixed: {{}}
panels:
{panels}
plane:
  x: {{name: phi, min: 0, max: 2*pi}}
  y: {{name: eps, min: 0.001, max: 0.999}}
atlas: {{h0: 0.01, h_max: 0.03}}
branches:
  - name: cs1
    kind: crossing_sliding
    start: {{phi: 2*pi/3, eps: 0.6}}
    locate: {{parameter: eps, direction: up}}
    max_steps: 3
"""
ORBIT = """\
problem: orb
orbits:
  - {name: orb, eps: 0.6, alpha: 0.456, phi: 2*pi/3}
"""
ALPHAS = {"pa": {"a": 0.40, "b": 0.45}, "pb": {"a": 0.50}}    # panel a in both files


class ReversedEngine(SerialEngine):
    """Runs the tasks, then hands their results back last first; keeps the names."""

    def map(self, fn, items, names=None, on_result=None) -> list:
        self.names = list(names)
        out = [fn(item) for item in items]
        for i in reversed(range(len(out))):
            on_result(i, out[i])
        return out


class FailingEngine(SerialEngine):
    def map(self, fn, items, names=None, on_result=None) -> list:
        raise TaskError(f"task {names[0]} failed: boom")


def _problems(root: Path) -> Path:
    root.mkdir()
    for name, alphas in ALPHAS.items():
        lines = "\n".join(f"  - {{name: {k}, fixed: {{alpha: {a}}}}}" for k, a in alphas.items())
        (root / f"{name}.yaml").write_text(PANELS.format(name=name, panels=lines))
    (root / "orb.yaml").write_text(ORBIT)
    return root


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    """(problems folder, output folder, the engine, times) of run_all over the tiny
    files, pb submitted first, then orb, then pa (unknown: last)."""
    d = tmp_path_factory.mktemp("reproduce")
    problems, engine = _problems(d / "problems"), ReversedEngine()
    engine.written = []

    def written(stem):           # what the early claims would find: the file complete
        engine.written.append((stem, (d / "out" / stem / "run.json").is_file()))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(reproduce, "TASK_SECONDS", {"pb": 2.0, "orb": 1.0})
        times = reproduce.run_all(problems, d / "out", engine, names=("pa", "orb", "pb"),
                                  written=written)
    return problems, d / "out", engine, times


def _json(p: Path) -> dict:
    return json.loads(p.read_text())


def test_each_panel_is_a_task_written_into_its_own_files_folder(reproduced):
    _, out, engine, times = reproduced
    assert engine.names == ["pb.yaml panel a", "run orb.yaml", "pa.yaml panel a",
                            "pa.yaml panel b"]           # one map, longest first
    assert sorted(times) == ["orb", "pa", "pb"] and min(times.values()) > 0
    assert sorted(p.name for p in out.iterdir()) == ["orb", "pa", "pb"]
    for name, alphas in ALPHAS.items():
        rec = _json(out / name / "run.json")
        assert rec["status"] == "complete" and rec["problem"] == name
        assert [p["name"] for p in rec["panels"]] == list(alphas)
        files = {str(p.relative_to(out / name)) for p in (out / name).rglob("*")}
        assert files == {"run.json", f"{name}.png"} | set(alphas) | {
            f"{k}/{f}" for k in alphas
            for f in ("run.json", "cs1.csv", f"{name}-{k}.h5", f"{name}-{k}.png")}
        for k, alpha in alphas.items():
            sub = _json(out / name / k / "run.json")
            assert sub["status"] == "complete" and sub["problem"] == f"{name}-{k}"
            assert sub["fixed"] == {"alpha": alpha}
            rows = (out / name / k / "cs1.csv").read_text().splitlines()
            col = rows[0].split(",").index("alpha")
            assert len(rows) > 3 and {float(r.split(",")[col]) for r in rows[1:]} == {alpha}
    assert _json(out / "orb" / "run.json")["orbits"][0]["orbit_type"] == "E4"


def test_a_resumed_panels_run_keeps_its_complete_panels(reproduced, tmp_path):
    """Interrupted in panel b (as run_file leaves it: b's run.json says running, no
    curves; no panels figure): --resume computes b only, and ends with the results
    of the uninterrupted run (here: reproduce's, so the two paths agree)."""
    problems, out, _, _ = reproduced
    run = tmp_path / "pa"
    shutil.copytree(out / "pa", run)
    rec = _json(run / "run.json")
    for k in ("figures", "figure_notes", "figure", "wall_time"):
        rec.pop(k)
    (run / "run.json").write_text(json.dumps({**rec, "status": "interrupted"}))
    sub = _json(run / "b" / "run.json")
    (run / "b" / "run.json").write_text(json.dumps({**sub, "status": "running",
                                                    "branches": []}))
    for f in [run / "pa.png"] + [p for p in (run / "b").iterdir() if p.name != "run.json"]:
        f.unlink()
    kept = {p.name: p.stat().st_mtime_ns for p in (run / "a").iterdir()}
    run_file(problems / "pa.yaml", run, quiet=True, resume=True)
    assert {p.name: p.stat().st_mtime_ns for p in (run / "a").iterdir()} == kept
    assert_same_results(out / "pa", run)


def test_a_failed_task_leaves_every_unfinished_panels_run_failed(tmp_path):
    problems, out = _problems(tmp_path / "problems"), tmp_path / "out"
    with pytest.raises(TaskError, match="boom"):
        reproduce.run_all(problems, out, FailingEngine(), names=("pa", "orb", "pb"))
    assert sorted(p.name for p in out.iterdir()) == ["pa", "pb"]     # orb: never arrived
    for name, alphas in ALPHAS.items():
        rec = _json(out / name / "run.json")
        assert rec["status"] == "failed" and "boom" in rec["error"]
        assert {_json(out / name / k / "run.json")["status"] for k in alphas} == {"running"}
        assert not (out / name / ".vdbvp.lock").exists()          # the folders were closed


def test_a_file_is_announced_written_once_after_its_last_task(reproduced):
    """``written`` (the early claims' cue) comes once per file, after its last task
    arrived and its run.json is on disk (the results come back last first: pa's two
    panels, then orb, then pb)."""
    _, _, engine, _ = reproduced
    assert engine.written == [("pa", True), ("orb", True), ("pb", True)]
