"""The command line, through a real subprocess: output shape and every bad input."""

import json
import subprocess
import sys

import pytest


def run(*args):
    return subprocess.run([sys.executable, "-m", "vdbvp.app.cli", *args], capture_output=True,
                          text=True, timeout=120)


def test_fig2_json():
    r = run("orbit", "--eps", "0.6", "--alpha", "0.456", "--phi", "2*pi/3", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) == {"system", "parameters", "signature", "orbit_type", "segments",
                        "mean_velocity", "outputs", "method"}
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
])
def test_bad_input(args, needle):
    r = run("orbit", *args)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr                 # one line, no traceback
    assert "Traceback" not in r.stderr
    assert needle in lines[0]


def test_unknown_command():
    r = run("orbits")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
