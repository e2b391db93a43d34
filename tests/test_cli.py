"""The command line: output shape and every bad input.

The output contract is checked through real subprocesses; the many bad inputs
through ``cli.main`` in this process (exit code, stdout, stderr: an uncaught
exception fails the test as a traceback would). Output folders, locks and
read-only disks use real runs, real processes and (where allowed) a real tmpfs.
"""

import json
import math
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from vdbvp.app.cli import main

ROOT = Path(__file__).resolve().parents[1]


def run(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "vdbvp.app.cli", *args], capture_output=True,
                          text=True, timeout=120, cwd=cwd, env=env)


def cli(capsys, *args):
    """(exit code, stdout, stderr) of ``vdbvp ARGS`` run in this process."""
    try:
        code = main(list(args))
    except SystemExit as exc:                  # argparse's own errors
        code = exc.code
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def one_line_error(code, out, err) -> str:
    assert code == 2, (code, err)
    assert out == "" and "Traceback" not in err
    lines = err.strip("\n").splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_fig2_json():
    r = run("orbit", "--eps", "0.6", "--alpha", "0.456", "--phi", "2*pi/3", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) == {"system", "parameters", "signature", "orbit_type", "segments",
                        "mean_velocity", "outputs", "method", "floquet", "stable",
                        "max_multiplier", "floquet_status", "floquet_message",
                        "floquet_method", "trivial_multiplier"}
    # a stick phase forgets the velocity: the one non-trivial multiplier is exactly 0
    assert out["floquet"] == [[0.0, 0.0]] and out["stable"] is True
    assert out["system"] == "vds"
    assert out["signature"] == ["I1", "I3", "I4", "I5"]
    assert out["orbit_type"] == "E4"
    assert out["parameters"]["phi"] == pytest.approx(2.0943951023931953, abs=1e-15)
    assert out["method"] == "simulation"
    segs = out["segments"]
    assert [s["mode"] for s in segs] == ["stick", "forward", "backward", "stick"]
    assert segs[0]["t_start"] == 0 and segs[-1]["t_end"] == pytest.approx(6.283185307179586)
    for a, b in zip(segs, segs[1:]):
        assert a["t_end"] == b["t_start"]


def test_plot_with_periods(tmp_path):
    png = tmp_path / "orbit.png"
    r = run("orbit", "--eps", "0.5", "--alpha", "0.456", "--phi", "pi/2", "--plot", str(png),
            "--periods", "4")
    assert r.returncode == 0, r.stderr
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert not [p for p in tmp_path.iterdir() if p.name != "orbit.png"]  # no temp files left


@pytest.mark.parametrize("args, needle", [
    (["--eps", "1.2", "--alpha", "0.4", "--phi", "0"], "eps = 1.2 is outside its domain (0, 1)"),
    (["--eps", "0", "--alpha", "0.4", "--phi", "0"], "eps = 0 is outside its domain (0, 1)"),
    (["--eps", "1", "--alpha", "0.4", "--phi", "0"], "eps = 1 is outside its domain (0, 1)"),
    (["--eps", "0.5", "--alpha", "1.5", "--phi", "0"], "alpha = 1.5 is outside its domain [0, 1]"),
    (["--eps", "0.5", "--alpha", "-0.1", "--phi", "0"], "alpha = -0.1 is outside"),
    (["--eps", "abc", "--alpha", "0.4", "--phi", "0"], "argument --eps: 'abc' is not a number"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "2*pi/"], "argument --phi"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "__import__('os')"], "argument --phi"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "inf"], "argument --phi"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "0", "--frobnicate"], "unrecognized arguments"),
    (["--eps", "0.5", "--alpha", "0.4"], "--phi"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "0", "--periods", "0"], "--periods"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "0", "--plot", "x.jpg"], "must end in .png"),
    # bounds: refused before any work
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "9**9**9"], "--phi: '9**9**9': a power"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "10**10**7"], "too large"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "0", "--ntst", "100000"], "--ntst: '100000' "
     "must be in 1..400"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "0", "--ncol", "9"], "--ncol: '9' must be in 2..7"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "0", "--ncol", "1"], "--ncol"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "0", "--periods", "100000000", "--plot",
      "x.png"], "--periods: '100000000' must be in 1..100"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "0", "--tol", "0"], "--tol"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "0", "--tol", "-1e-3"], "--tol"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "0", "--tol", "nan"], "--tol"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "0", "--plot", "/no/such/folder/x.png"],
     "the folder /no/such/folder does not exist"),
    (["--eps", "0.5", "--alpha", "0.4", "--phi", "0", "--plot", "FOLDER"], None),
    # systems and parameters
    (["--system", "friction_oscillator", "--eps", "0.5"], "shorthands for the vds system only"),
    (["--system", "friction_oscillator", "--param", "k=1"], "missing parameters c, A, mu for "
     "friction_oscillator (parameters: k, c, A, mu)"),
    (["--param", "eps=0.5", "--param", "alpha=0.4", "--param", "phi=0", "--param", "beta=1"],
     "unknown parameter 'beta' for vds (parameters: eps, alpha, phi)"),
    (["--eps", "0.5", "--param", "eps=0.4", "--alpha", "0", "--phi", "0"], "eps is given twice"),
    (["--param", "eps"], "write NAME=VALUE"),
    (["--param", "eps=abc"], "'abc' is not a number"),
    (["--system", "belt", "--param", "k=1"], "unknown system 'belt' (built-in: vds"),
    (["--system", "no_such_module_h2:make"], "cannot import no_such_module_h2"),
])
def test_bad_input(capsys, tmp_path, args, needle):
    if needle is None:                                 # a folder named like the figure
        (tmp_path / "d.png").mkdir()
        args, needle = args[:-1] + [str(tmp_path / "d.png")], "is a folder; give a file name"
    t0 = time.perf_counter()
    msg = one_line_error(*cli(capsys, "orbit", *args))
    assert time.perf_counter() - t0 < 5
    assert needle in msg, msg


def test_bad_input_through_a_real_process():
    r = run("orbit", "--eps", "0.5", "--alpha", "0.4", "--phi", "9**9**9")
    assert r.returncode == 2 and r.stdout == "" and len(r.stderr.strip().splitlines()) == 1
    assert "too large" in r.stderr


def test_unknown_command():
    r = run("orbits")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("args, needle", [
    (["run", "problems/fig2.yaml", "--workers", "60"], "--workers: '60' must be in 1.."),
    (["run", "problems/fig2.yaml", "--workers", "0"], "--workers"),
    (["run", "problems/fig2.yaml", "--out", ""], "--out: '' is not a folder name"),
    (["run", "problems/fig2.yaml", "--out", "  "], "is not a folder name"),
    (["run", "problems/fig2.yaml", "--out", str(ROOT / "README.md")], "is a file, not a folder"),
    (["run", "problems/fig2.yaml", "--out", str(ROOT / "README.md" / "x")], "is a file"),
    (["reproduce", "--out", str(ROOT / "README.md")], "is a file, not a folder"),
    (["reproduce", "--out", ""], "is not a folder name"),
    (["reproduce", "--workers", "1000"], "--workers"),
])
def test_bad_run_arguments(capsys, args, needle):
    args = [str(ROOT / a) if a.startswith("problems/") else a for a in args]
    t0 = time.perf_counter()
    msg = one_line_error(*cli(capsys, *args))
    assert time.perf_counter() - t0 < 5
    assert needle in msg, msg


# ---------------------------------------------------------------- systems
def test_systems_listing(capsys):
    code, out, _ = cli(capsys, "systems", "--json")
    assert code == 0
    systems = {s["name"]: s for s in json.loads(out)}
    assert {"vds", "friction_oscillator"} <= set(systems)
    vds = systems["vds"]
    assert [p["name"] for p in vds["parameters"]] == ["eps", "alpha", "phi"]   # the paper's
    assert vds["parameters"][0]["domain"] == "(0, 1)" and vds["parameters"][0]["description"]
    assert [s["name"] for s in vds["states"]] == ["v", "t"]
    assert vds["modes"] == ["stick", "forward", "backward"]
    assert "Li & Jiang 2018" in vds["description"]
    code, text, _ = cli(capsys, "systems")
    assert code == 0 and text.startswith("vds: The vibration-driven system")
    assert "parameter mu" in text


def test_generic_orbit_equals_the_shorthands(capsys):
    a = cli(capsys, "orbit", "--eps", "0.6", "--alpha", "0.456", "--phi", "2*pi/3", "--json")
    b = cli(capsys, "orbit", "--system", "vds", "--param", "phi=2*pi/3", "--param", "eps=0.6",
            "--param", "alpha=0.456", "--json")
    assert a[0] == b[0] == 0
    assert json.loads(a[1]) == json.loads(b[1])


def test_whole_turns_of_phi_are_dropped_exactly(capsys):
    a = json.loads(cli(capsys, "orbit", "--eps", "0.6", "--alpha", "0.456", "--phi", "2*pi/3",
                       "--json")[1])
    t0 = time.perf_counter()
    code, out, err = cli(capsys, "orbit", "--eps", "0.6", "--alpha", "0.456", "--phi",
                         "2*pi/3 + 2*pi*10**9", "--json")
    assert code == 0 and time.perf_counter() - t0 < 10, err
    b = json.loads(out)
    assert b["parameters"]["phi"] == pytest.approx(2 * math.pi / 3, rel=1e-15)
    assert b["signature"] == a["signature"] == ["I1", "I3", "I4", "I5"]     # Fig. 2
    assert b["mean_velocity"] == pytest.approx(a["mean_velocity"], abs=1e-12)


def test_friction_oscillator_by_param(capsys):
    code, out, err = cli(capsys, "orbit", "--system", "friction_oscillator", "--param", "k=1",
                         "--param", "c=0.2", "--param", "A=2", "--param", "mu=0.5", "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["system"] == "friction_oscillator"
    assert res["parameters"] == {"k": 1.0, "c": 0.2, "A": 2.0, "mu": 0.5}
    assert res["segments"][-1]["t_end"] == pytest.approx(2 * math.pi)


MODEL = """
from vdbvp.systems.vds import make_vds

def make():
    return make_vds()
"""


def test_system_by_import_path_from_the_working_folder(tmp_path):
    (tmp_path / "my_vds_h2.py").write_text(MODEL)
    r = run("orbit", "--system", "my_vds_h2:make", "--param", "eps=0.6", "--param", "alpha=0.456",
            "--param", "phi=2*pi/3", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["system"] == "my_vds_h2:make" and out["signature"] == ["I1", "I3", "I4", "I5"]
    r = run("orbit", "--system", "my_vds_h2:make", "--eps", "0.6", cwd=tmp_path)
    assert r.returncode == 2 and "shorthands for the vds system only" in r.stderr


# ----------------------------------------------------------- output folders
ONE_ORBIT = "problem: one\norbits:\n  - {name: a, eps: 0.6, alpha: 0.456, phi: 2*pi/3}\n"


def test_a_second_run_into_a_used_folder(capsys, tmp_path):
    run_file = tmp_path / "one.yaml"
    run_file.write_text(ONE_ORBIT)
    out = tmp_path / "out"
    old = os.umask(0o022)
    try:
        code, _, err = cli(capsys, "run", str(run_file), "--out", str(out), "--quiet")
    finally:
        os.umask(old)
    assert code == 0, err
    rec = json.loads((out / "run.json").read_text())
    assert rec["status"] == "complete" and rec["orbits"][0]["orbit_type"] == "E4"
    for f in out.iterdir():                          # the umask, not mkstemp's 0o600
        assert f.stat().st_mode & 0o777 == 0o644, f
    (out / "stale.csv").write_text("from an older run")
    msg = one_line_error(*cli(capsys, "run", str(run_file), "--out", str(out), "--quiet"))
    assert "holds the results of a previous run (problem one, status complete)" in msg
    assert (out / "stale.csv").exists()
    msg = one_line_error(*cli(capsys, "run", str(run_file), "--out", str(out), "--resume"))
    assert "nothing to resume (that run is complete)" in msg
    code, _, err = cli(capsys, "run", str(run_file), "--out", str(out), "--quiet", "--force")
    assert code == 0, err
    assert not (out / "stale.csv").exists()
    assert sorted(f.name for f in out.iterdir()) == ["a.json", "a.png", "one.png", "run.json"]


def test_a_locked_folder_is_refused(capsys, tmp_path):
    run_file = tmp_path / "one.yaml"
    run_file.write_text(ONE_ORBIT)
    out = tmp_path / "out"
    code = f"""
        import time
        from vdbvp.app.outdir import OutputFolder
        folder = OutputFolder.open({str(out)!r})
        print("locked", flush=True)
        time.sleep(60)
    """
    child = subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], stdout=subprocess.PIPE,
                             text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        assert child.stdout.readline().strip() == "locked"
        t0 = time.perf_counter()
        msg = one_line_error(*cli(capsys, "run", str(run_file), "--out", str(out), "--quiet"))
        assert "another vdbvp run is writing into this folder" in msg
        assert time.perf_counter() - t0 < 5
    finally:
        child.kill()
        child.wait()
    assert not (out / "run.json").exists()


def _tmpfs_allowed() -> bool:
    r = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"],
                       capture_output=True) if os.path.exists("/usr/bin/unshare") else None
    return r is not None and r.returncode == 0


@pytest.mark.skipif(not _tmpfs_allowed(), reason="needs unshare -m and mount")
def test_read_only_output_folder_is_refused_before_work(tmp_path):
    (tmp_path / "one.yaml").write_text(ONE_ORBIT)
    disk = tmp_path / "disk"
    disk.mkdir()
    cmd = (f"mount -t tmpfs -o size=64m tmpfs {disk} && mount -o remount,ro {disk} && "
           f"exec {sys.executable} -m vdbvp.app.cli run {tmp_path / 'one.yaml'} --out {disk}/out")
    t0 = time.perf_counter()
    r = subprocess.run(["unshare", "-m", "sh", "-c", cmd], capture_output=True, text=True,
                       timeout=60, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2 and r.stdout == "", r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "read-only file system" in r.stderr
    assert time.perf_counter() - t0 < 10


def test_orbit_multiplier_of_a_stick_free_orbit_is_its_closed_form():
    """E6 (eps = 0.2, phi = 2 pi/3): the multiplier is dP/dv0 of the period map, the
    product of the accelerations after/before each velocity reversal (oracle)."""
    import math

    from vdbvp.audit import vds_oracle as oracle
    mu = oracle.e6_multiplier(0.2, 0.456, 2 * math.pi / 3)
    for method in ("simulation", "collocation"):
        r = run("orbit", "--eps", "0.2", "--alpha", "0.456", "--phi", "2*pi/3", "--json",
                "--method", method)
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)
        assert out["orbit_type"] == "E6" and out["floquet_status"] == "ok"
        assert out["floquet"] == [[pytest.approx(mu, abs=1e-9), 0.0]]
        assert out["stable"] is True
    text = run("orbit", "--eps", "0.2", "--alpha", "0.456", "--phi", "2*pi/3").stdout
    assert f"Floquet multipliers: {mu:.6f}"[:30] in text and "stable" in text


@pytest.mark.parametrize("problem", ["family-eps", "sweep-alpha", "optimize-drift"])
def test_runs_with_png_figures_only_refuse_pdf_before_any_work(problem, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(ROOT / "problems" / f"{problem}.yaml"), "--out", str(out),
                 "--format", "pdf", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "draws its figures as PNG only, not pdf" in err and len(err.splitlines()) == 1
    assert not out.exists()
