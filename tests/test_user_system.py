"""A user's own system by import path, end to end: run file beside its module, discovery
with worker processes, a restart from the HDF5 file in a fresh process with no registry,
and the same curves whether a built-in system is named or imported."""
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _model_source() -> str:
    """The tutorial's system as a module with a factory ``make()``."""
    code = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "tutorial.md").read_text(),
                      flags=re.S)[0].split("# one orbit")[0]
    head, body = code.split('s = HybridSystem("anisotropic_plate")')
    body = "\n".join(("    " + ln) if ln.strip() else ln for ln in body.splitlines())
    return head + 'def make():\n    s = HybridSystem("anisotropic_plate")' + body + "\n    return s\n"


def _vdbvp(*args, cwd):
    return subprocess.run([sys.executable, "-m", "vdbvp", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=900, env={**__import__("os").environ,
                                                       "PYTHONPATH": str(ROOT)})


@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    d = tmp_path_factory.mktemp("plate")
    (d / "models").mkdir()
    (d / "models" / "plate_model.py").write_text(_model_source())
    (d / "models" / "plate.yaml").write_text("""problem: plate
system: "plate_model:make"
fixed: {}
plane:
  x: {name: mu_f, min: 0.2, max: 0.8}
  y: {name: mu_b, min: 0.2, max: 0.8}
atlas: {h0: 0.01, h_max: 0.05, max_steps: 60}
discover: {grid: [3, 3], verify: [5, 5]}
""")
    elsewhere = tmp_path_factory.mktemp("elsewhere")      # not the run file's folder
    r = _vdbvp("run", str(d / "models" / "plate.yaml"), "--out", str(d / "out"), "--quiet",
               "--workers", "2", cwd=elsewhere)
    assert r.returncode == 0, r.stderr
    return d


def test_discovery_of_a_user_system_with_workers(plate):
    rec = json.loads((plate / "out" / "run.json").read_text())
    assert rec["status"] == "complete" and rec["system"] == "plate_model:make"
    d = rec["discovery"]
    assert rec["branches"] and not d["unclassified"] and not d["unexplained"], d
    assert all(s["separating"] == s["samples"] for s in d["separation"].values())
    assert {b["kind"] for b in rec["branches"]} <= {"crossing_sliding", "switching_sliding",
                                                    "adding_sliding", "grazing_sliding"}


def test_restart_from_the_file_alone(plate, tmp_path):
    rec = json.loads((plate / "out" / "run.json").read_text())
    name = rec["branches"][0]["name"]
    code = f"""
import numpy as np
from vdbvp.app.outputs import load_solution
sol = load_solution({str(plate / 'out' / 'plate.h5')!r}, {name!r}, 3)
res = np.abs(np.asarray(sol.bvp.F(sol.w, sol.p))).max()
print(sol.bvp.system.name, res)
"""
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300, env={**__import__("os").environ,
                                                    "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    system, res = r.stdout.split()
    assert system == "anisotropic_plate" and float(res) < 1e-9


CS1 = """problem: {name}
system: "{ref}"
fixed: {{alpha: 0.456}}
plane:
  x: {{name: phi, min: 0, max: 2*pi}}
  y: {{name: eps, min: 0.001, max: 0.999}}
branches:
  - name: cs1
    kind: crossing_sliding
    start: {{phi: 2*pi/3, eps: 0.71}}
    locate: {{parameter: eps, direction: up}}
    max_steps: 10
"""


def test_a_built_in_system_by_import_path_gives_the_same_curve(tmp_path):
    csv = {}
    for name, ref in (("named", "vds"), ("imported", "vdbvp.systems.vds:make_vds")):
        (tmp_path / f"{name}.yaml").write_text(CS1.format(name=name, ref=ref))
        r = _vdbvp("run", str(tmp_path / f"{name}.yaml"), "--out", str(tmp_path / name),
                   "--quiet", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        csv[name] = (tmp_path / name / "cs1.csv").read_text()
    assert csv["named"] == csv["imported"] and csv["named"].count("\n") > 10
