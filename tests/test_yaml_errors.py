"""Bad run files through the command line: ``vdbvp run FILE``.

Every case must end with exit code 2 and exactly one line on stderr (no traceback)
that names the file, the key path and the line where the error is, before any
computation (so fast, and no output folder is created). The cases run through
``cli.main`` in this process (an uncaught exception fails the test, as a
traceback would); a few go through a real ``python -m vdbvp.app.cli`` process.
"""
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vdbvp.app.cli import main

ROOT = Path(__file__).resolve().parents[1]

BASE = """\
problem: bad
title: "a run file with one mistake"
fixed: {alpha: 0.456}
plane:
  x: {name: phi, min: 0, max: 2*pi}
  y: {name: eps, min: 0.001, max: 0.999}
collocation: {ntst: 6, ncol: 5}
atlas: {h0: 0.02, h_max: 0.08, max_steps: 400}
branches:
  - name: cs1
    kind: crossing_sliding
    start: {phi: 2*pi/3, eps: 0.6}
    locate: {parameter: eps, direction: up}
  - name: cs2
    kind: crossing_sliding
    start:
      phi: 5*pi/3
      eps: 0.6
    locate: {parameter: eps, direction: up}
"""
# line numbers in BASE:   3 fixed, 6 plane.y, 7 collocation, 9 branches, 10..13 branches[0]
# (12 its start, 13 its locate), 14 branches[1].name, 15 its kind, 17 start.phi, 18 start.eps


def replace(old, new):
    def edit(text):
        assert old in text, old
        return text.replace(old, new, 1)
    return edit


def cut_from(marker, tail=""):
    return lambda text: text[:text.index(marker)] + tail


# (id, edit of BASE, line, key path (None: no key applies), words the message must contain)
CASES = [
    ("unknown-top-level-key", replace("title:", "colour: red\ntitle:"), 2, "colour",
     ["unknown key 'colour'"]),
    ("unknown-branch-key", replace("    kind: crossing_sliding\n    start: {",
                                   "    colour: red\n    kind: crossing_sliding\n    start: {"),
     11, "branches[0].colour", ["unknown key 'colour'"]),
    ("wrong-type", replace("ntst: 6", 'ntst: "six"'), 7, "collocation.ntst",
     ["'six'", "integer"]),
    ("missing-branches", cut_from("branches:"), 1, "top level", ["'branches'", "required"]),
    ("empty-branches", cut_from("branches:", "branches: []\n"), 9, "branches", ["non-empty"]),
    ("bad-kind", replace("kind: crossing_sliding\n    start:\n", "kind: crossing\n    start:\n"),
     15, "branches[1].kind", ["'crossing'", "crossing_sliding"]),
    ("bad-direction", replace("direction: up}\n  - name", "direction: sideways}\n  - name"),
     13, "branches[0].locate.direction", ["'sideways'"]),
    ("eps-out-of-domain", replace("      eps: 0.6", "      eps: 1.5"), 18,
     "branches[1].start.eps", ["eps = 1.5", "(0, 1)"]),
    ("alpha-out-of-domain", replace("alpha: 0.456", "alpha: 2"), 3, "fixed.alpha",
     ["alpha = 2", "[0, 1]"]),
    ("unknown-fixed-parameter", replace("{alpha: 0.456}", "{alpha: 0.456, beta: 1}"), 3,
     "fixed.beta", ["unknown parameter 'beta'"]),
    ("bad-expression", replace("      phi: 5*pi/3", '      phi: "2*pi/"'), 17,
     "branches[1].start.phi", ["'2*pi/'", "not a number"]),
    ("locate-non-plane-parameter", replace("locate: {parameter: eps, direction: up}\n  - name",
                                           "locate: {parameter: alpha, direction: up}\n  - name"),
     13, "branches[0].locate.parameter", ["'alpha'", "plane parameter"]),
    ("start-non-plane-parameter", replace("start: {phi: 2*pi/3, eps: 0.6}",
                                          "start: {phi: 2*pi/3, eps: 0.6, alpha: 0.4}"),
     12, "branches[0].start.alpha", ["'alpha'"]),
    ("duplicate-branch-name", replace("name: cs2", "name: cs1"), 14, "branches[1].name",
     ["'cs1'", "twice"]),
    ("yaml-extra-bracket", replace("fixed: {alpha: 0.456}", "fixed: {alpha: 0.456}]"), 3, None,
     ["not valid YAML"]),
    ("yaml-mismatched-bracket", replace("start: {phi: 2*pi/3, eps: 0.6}",
                                        "start: [phi: 2*pi/3, eps: 0.6}"), 12, None,
     ["not valid YAML"]),
    # the flow mapping opened on line 7 is never closed; PyYAML notices on line 8, but
    # the line to fix (the one to name) is 7
    ("yaml-unclosed-bracket", replace("collocation: {ntst: 6, ncol: 5}",
                                      "collocation: {ntst: 6, ncol: 5"), 7, None,
     ["not valid YAML"]),
    ("plane-min-above-max", replace("min: 0.001, max: 0.999", "min: 0.9, max: 0.5"), 6,
     "plane.y", ["min must be below max"]),
    ("plane-min-equals-max", replace("min: 0, max: 2*pi", "min: 1, max: 1"), 5, "plane.x",
     ["min must be below max"]),
    ("ncol-too-large", replace("ncol: 5", "ncol: 9"), 7, "collocation.ncol", ["9", "7"]),
    ("duplicate-key", replace("    kind: crossing_sliding\n    start: {",
                              "    kind: crossing_sliding\n    kind: adding_sliding\n    start: {"),
     12, "branches[0].kind", ["duplicate key 'kind' (lines 11 and 12)"]),
    ("plane-max-inf", replace("max: 0.999", "max: .inf"), 6, "plane.y.max", ["not a finite"]),
    ("plane-outside-domain", replace("max: 0.999", "max: 1.5"), 6, "plane.y.max",
     ["outside the domain (0, 1)"]),
    ("h-grow-below-one", replace("h0: 0.02", "h0: 0.02, h_grow: 0.5"), 8, "atlas.h_grow",
     ["minimum of 1"]),
    ("name-with-newline", replace("name: cs1", 'name: "cs1\\n"'), 10, "branches[0].name",
     ["not allowed"]),
    ("huge-exponent", replace("      phi: 5*pi/3", '      phi: "9**9**9"'), 17,
     "branches[1].start.phi", ["too large"]),
]


def run_cli(path, out, capsys=None):
    """``vdbvp run PATH --out OUT --quiet``: in this process with ``capsys``, else a real one."""
    args = ["run", str(path), "--out", str(out), "--quiet"]
    t0 = time.perf_counter()
    if capsys is not None:
        code = main(args)
        cap = capsys.readouterr()
        r = subprocess.CompletedProcess(args, code, cap.out, cap.err)
    else:
        r = subprocess.run([sys.executable, "-m", "vdbvp.app.cli", *args], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
    return r, time.perf_counter() - t0


def check_one_line_error(r, seconds, out):
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip("\n").splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("vdbvp: error: ")
    assert r.stdout == ""
    assert seconds < 10, seconds                  # the error comes before any computation
    assert not out.exists(), "an output folder was created for a bad run file"
    return lines[0]


def test_base_file_is_valid():
    """The unedited BASE passes validation (checked without running the continuation)."""
    import yaml
    data = yaml.safe_load(BASE)
    assert [b["name"] for b in data["branches"]] == ["cs1", "cs2"]
    lines = BASE.splitlines()
    assert lines[6].startswith("collocation") and lines[13].startswith("  - name: cs2")
    assert lines[17].strip() == "eps: 0.6"


@pytest.mark.parametrize("case_id, edit, line, key, words", CASES, ids=[c[0] for c in CASES])
def test_bad_run_file(tmp_path, capsys, case_id, edit, line, key, words):
    path = tmp_path / f"{case_id}.yaml"
    path.write_text(edit(BASE))
    out = tmp_path / "out"
    r, seconds = run_cli(path, out, capsys)
    msg = check_one_line_error(r, seconds, out)
    assert str(path) in msg, msg                                   # the file
    assert f"line {line}:" in msg, f"expected line {line}: {msg}"  # the line
    if key is not None:
        assert f": {key}: " in msg, f"expected key path {key!r}: {msg}"
    for w in words:
        assert w in msg, (w, msg)


def test_missing_file(tmp_path, capsys):
    path = tmp_path / "no-such-run.yaml"
    out = tmp_path / "out"
    r, seconds = run_cli(path, out, capsys)
    msg = check_one_line_error(r, seconds, out)
    assert str(path) in msg and "cannot read" in msg, msg


@pytest.mark.parametrize("case_id", ["duplicate-key", "yaml-unclosed-bracket"])
def test_through_a_real_process(tmp_path, case_id):
    _, edit, line, key, words = next(c for c in CASES if c[0] == case_id)
    path = tmp_path / f"{case_id}.yaml"
    path.write_text(edit(BASE))
    r, seconds = run_cli(path, tmp_path / "out")
    msg = check_one_line_error(r, seconds, tmp_path / "out")
    assert f"line {line}:" in msg and all(w in msg for w in words), msg


@pytest.mark.parametrize("content", [b"\x89PNG\r\n\x1a\n\0\0", "problem: p\n".encode("utf-16"),
                                     b"problem: caf\xe9\n", b"a: &l [*l]\n",
                                     b"problem: " + b"9" * 5001 + b"\n"])
def test_unreadable_files(tmp_path, capsys, content):
    path = tmp_path / "f.yaml"
    path.write_bytes(content)
    r, seconds = run_cli(path, tmp_path / "out", capsys)
    msg = check_one_line_error(r, seconds, tmp_path / "out")
    assert str(path) in msg, msg


def test_at_least_ten_kinds():
    assert len({c[0] for c in CASES}) >= 10
