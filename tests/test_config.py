"""Run files as typed configuration (vdbvp.app.config) and systems by name or import path.

Each bad file must give ONE line naming the file, the line and the key, fast
(the limits are checked before anything is expanded or computed). Expected
values are written out by hand (multiples of pi, the paper's points).
"""

import math
import sys
import time

import pytest

from vdbvp.app.config import (Axis, BranchSpec, DiscoverOptions, OrbitSpec, Panel, Plane,
                              RunConfig, load_run)
from vdbvp.app.schema import read_yaml
from vdbvp.core.atlas import AtlasOptions
from vdbvp.core.collocation import Collocation
from vdbvp.core.model import HybridSystem
from vdbvp.errors import VdbvpError
from vdbvp.systems import SYSTEMS, SystemRefError, builtin, resolve

from test_yaml_errors import BASE, ROOT

TWO_PI = 2 * math.pi


def refused(tmp_path, content, line=None, key=None, words=(), name="bad.yaml"):
    """Write ``content`` (str or bytes), load it, return the one-line message."""
    path = tmp_path / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    t0 = time.perf_counter()
    with pytest.raises(VdbvpError) as exc:
        load_run(path)
    assert time.perf_counter() - t0 < 2.0
    msg = str(exc.value)
    assert len(msg.splitlines()) == 1, msg
    assert msg.startswith(f"{path}: "), msg
    if line is not None:
        assert f": line {line}:" in msg, (line, msg)
    if key is not None:
        assert f": {key}: " in msg, (key, msg)
    for w in words:
        assert w in msg, (w, msg)
    return msg


def edit(old, new):
    assert old in BASE, old
    return BASE.replace(old, new, 1)


# ------------------------------------------------------------- shipped files
def test_fig3_as_typed_objects():
    cfg = load_run(ROOT / "problems" / "fig3.yaml")
    assert isinstance(cfg, RunConfig) and cfg.system_ref == "vds"
    assert cfg.plane == Plane(Axis("phi", 0.0, TWO_PI), Axis("eps", 0.001, 0.999))
    assert cfg.fixed == {"alpha": 0.456}
    assert isinstance(cfg.collocation, Collocation) and cfg.collocation.ntst == 6
    assert cfg.collocation.adapt is False
    assert isinstance(cfg.atlas, AtlasOptions) and cfg.atlas.h_max == 0.02
    assert isinstance(cfg.discover, DiscoverOptions) and cfg.discover.grid == (16, 10)
    assert cfg.discover.names["cs2"] == (5 * math.pi / 3, 0.7179754)
    line = _line_of(ROOT / "problems" / "fig3.yaml", "cs2:")
    assert cfg.where(("discover", "names", "cs2")) == \
        f"{ROOT / 'problems' / 'fig3.yaml'}: line {line}: discover.names.cs2"


def test_every_shipped_run_file_loads():
    files = sorted((ROOT / "problems").glob("*.yaml")) + sorted((ROOT / "docs").glob("**/*.yaml"))
    assert len(files) >= 10
    for f in files:
        cfg = load_run(f)
        assert cfg.branches or cfg.discover or cfg.orbits or cfg.optimize or cfg.families, f


def test_branches_panels_and_orbits():
    fig8 = load_run(ROOT / "problems" / "fig8.yaml")
    br = fig8.branches[3]
    assert isinstance(br, BranchSpec) and br.name == "zd2-E6" and br.kind == "zero_drift"
    assert br.start == {"phi": math.pi + 0.05, "eps": 0.2}
    assert (br.locate_parameter, br.locate_direction, br.on_inadmissible) == ("phi", "up", "stop")
    fig6 = load_run(ROOT / "problems" / "fig6.yaml")
    assert fig6.panels[1] == Panel("b", "(b)", {"phi": TWO_PI / 3}, {"phi": TWO_PI / 3})
    one = fig6.for_panel(fig6.panels[2])
    assert (one.problem, one.fixed, one.panels) == ("fig6-c", {"phi": 4 * math.pi / 3}, ())
    fig4 = load_run(ROOT / "problems" / "fig4.yaml")
    assert fig4.orbits[4] == OrbitSpec("e", {"eps": 0.6, "alpha": 0.456, "phi": 5 * math.pi / 3},
                                       "(e) E5", None)


def _line_of(path, start: str) -> int:
    """The 1-based line of the file that starts (after indentation) with ``start``."""
    lines = path.read_text().splitlines()
    return next(i for i, line in enumerate(lines, 1) if line.strip().startswith(start))


def test_numerics_for_the_runner():
    cfg = load_run(ROOT / "problems" / "fig8.yaml")
    assert cfg.line(("branches", 1)) == _line_of(ROOT / "problems" / "fig8.yaml",
                                                 "- name: zd1-E4")
    assert (cfg.branches[0].locate_parameter, cfg.branches[0].locate_direction) == ("phi", "up")
    assert cfg.plane.x == Axis("phi", 0.0, TWO_PI)
    n = cfg.numerics
    assert n.collocation == Collocation(ntst=6, ncol=5, adapt=False)
    assert n.corrector.name == "newton" and n.corrector.fallback.name == "ipopt"
    assert n.atlas.max_steps == 600


# ------------------------------------------------------------ numbers, angles
def test_every_float_form_and_exact_angles(tmp_path):
    text = edit("{alpha: 0.456}", "{alpha: 4.56e-1}").replace(
        "start: {phi: 2*pi/3, eps: 0.6}", "start: {phi: 2*pi/3 + 2*pi*10**9, eps: 6E-1}").replace(
        "min: 0.001, max: 0.999", "min: 1e-3, max: .999")
    (tmp_path / "ok.yaml").write_text(text)
    cfg = load_run(tmp_path / "ok.yaml")
    assert cfg.fixed == {"alpha": 0.456} and cfg.plane.y == Axis("eps", 0.001, 0.999)
    assert cfg.branches[0].start["eps"] == 0.6
    assert cfg.branches[0].start["phi"] == pytest.approx(TWO_PI / 3, rel=1e-15)


@pytest.mark.parametrize("value, words", [
    (".inf", ".inf is not a finite number"), ("-.inf", "not a finite"), (".nan", "not a finite"),
    ("1e999", "not a finite"), ("'9**9**9'", "too large"), ("'10**10**7'", "too large"),
    ("1:30", "not a number"), ("''", "empty"), ("'1e308*10'", "not a finite"),
    ("0x1F", None), ("5" * 5001, "integer of 5001 digits")])
def test_bad_numbers(tmp_path, value, words):
    text = edit("{alpha: 0.456}", f"{{alpha: {value}}}")
    if words is None:                                 # hex is a number, and outside [0, 1]
        refused(tmp_path, text, 3, "fixed.alpha", ["alpha = 31"])
    else:
        refused(tmp_path, text, 3, "fixed.alpha", [words])


@pytest.mark.parametrize("old, new, line, key, words", [
    ("y: {name: eps, min: 0.001, max: 0.999}", "y: {name: eps, min: 0.001, max: 1.5}", 6,
     "plane.y.max", ["eps max = 1.5", "outside the domain (0, 1)"]),
    ("y: {name: eps, min: 0.001, max: 0.999}", "y: {name: eps, min: 0, max: 0.9}", 6,
     "plane.y.min", ["outside the domain"]),
    ("y: {name: eps, min: 0.001, max: 0.999}", "y: {name: eps, min: 0.001, max: .inf}", 6,
     "plane.y.max", ["not a finite"]),
    ("h0: 0.02", "h0: 0.02, h_grow: 0.5", 8, "atlas.h_grow", ["0.5 is less than the minimum of 1"]),
    ("h0: 0.02", "h0: 0.5", 8, "atlas", ["h0 <= h_max"]),
    ("max_steps: 400", "max_steps: 1000000000", 8, "atlas.max_steps", ["maximum"]),
    ("ntst: 6", "ntst: 100000", 7, "collocation.ntst", ["maximum of 400"]),
    ("ncol: 5}", "ncol: 5, max_ntst: 1000}", 7, "collocation.max_ntst", ["maximum"]),
    ("ncol: 5}", "ncol: 5, tol: 0}", 7, "collocation.tol", ["minimum"]),
    ("locate: {parameter: eps, direction: up}\n  - name",
     "locate: {parameter: eps, direction: up}\n    user_values: {eps: [.nan]}\n  - name",
     14, "branches[0].user_values.eps[0]", ["not a finite"]),
    ("locate: {parameter: eps, direction: up}\n  - name",
     "locate: {parameter: eps, direction: up}\n    user_values: {alpha: [0.3]}\n  - name",
     14, "branches[0].user_values.alpha", ["user values are for phi, eps, mean_velocity"]),
    ("locate: {parameter: eps, direction: up}\n  - name",
     "locate: {parameter: eps, direction: up}\n    max_steps: 99999999\n  - name",
     14, "branches[0].max_steps", ["maximum"]),
    ("start: {phi: 2*pi/3, eps: 0.6}", "start: {phi: 2*pi/3, eps: 0.0005}", 12,
     "branches[0].start.eps", ["outside the plane [0.001, 0.999]"]),
])
def test_semantic_checks(tmp_path, old, new, line, key, words):
    refused(tmp_path, edit(old, new), line, key, words)


def test_discovery_sizes_and_names(tmp_path):
    head = BASE[:BASE.index("branches:")]
    refused(tmp_path, head + "discover: {grid: [200, 200]}\n", 9, "discover.grid",
            ["40000 cells is too many"])
    refused(tmp_path, head + "discover: {grid: [20, 20], verify: [400, 400]}\n", 9,
            "discover.verify", ["too many"])
    for bad in ("../../ESCAPED", "/abs/path/ABSOLUTE"):
        refused(tmp_path, head + f"discover:\n  grid: [8, 8]\n  names:\n    '{bad}': [1, 0.5]\n",
                12, f"discover.names.{bad}", ["curve name", "not allowed"])
    refused(tmp_path, head + "discover:\n  grid: [8, 8]\n  names: {cs1: [1, 1.5]}\n", 11,
            "discover.names.cs1.eps", ["outside the plane"])


@pytest.mark.parametrize("old, new, line, key", [
    ("name: cs1", 'name: "cs1\\n"', 10, "branches[0].name"),
    ("name: cs1", 'name: ""', 10, "branches[0].name"),
    ("name: cs1", "name: ../../ESCAPED", 10, "branches[0].name"),
    ("problem: bad", 'problem: "/abs/path/ABSOLUTE"', 1, "problem"),
    ("problem: bad", "problem: ''", 1, "problem"),
])
def test_names(tmp_path, old, new, line, key):
    refused(tmp_path, edit(old, new), line, key, ["not allowed"])


def test_panel_and_orbit_names(tmp_path):
    refused(tmp_path, BASE.replace("fixed: {alpha: 0.456}", "fixed: {}\npanels:\n"
                                   "  - {name: '../x', fixed: {alpha: 0.4}}"),
            5, "panels[0].name", ["panel name"])
    refused(tmp_path, "problem: p\norbits:\n  - {name: 'a\\n', eps: 0.5, alpha: 0.4, phi: 0}\n",
            3, "orbits[0].name", ["orbit name"])
    refused(tmp_path, "problem: p\norbits:\n  - {name: a, eps: 0.5, alpha: 0.4}\n",
            3, "orbits[0]", ["'phi' is required"])
    refused(tmp_path, "problem: p\nfixed: {}\norbits:\n  - {name: a, eps: 0.5, alpha: 0.4, "
            "phi: 0}\n", 2, "fixed", ["remove 'fixed'"])


# ------------------------------------------------------------- YAML itself
def test_alias_bomb_is_refused_fast(tmp_path):
    lines = ['a0: &a0 ["x", "x", "x", "x", "x", "x", "x", "x", "x", "x"]']
    for k in range(1, 9):
        refs = ", ".join([f"*a{k - 1}"] * 10)
        lines.append(f"a{k}: &a{k} [{refs}]")
    msg = refused(tmp_path, "problem: bomb\n" + "\n".join(lines) + "\n", words=["expands to more"])
    assert "a" in msg


@pytest.mark.parametrize("content, words", [
    ("problem: p\nfixed: &l [*l]\n", "recursive alias"),
    ("problem: p\nfixed: " + "[" * 10000 + "]" * 10000 + "\n", "nested deeper"),
    ("problem: p\nfixed:\n" + "".join("  " * (k + 1) + f"k{k}:\n" for k in range(200)),
     "nested deeper"),
    ("problem: p\nx0: &x0 [1]\n" + "".join(f"x{k}: &x{k} [*x{k - 1}]\n" for k in range(1, 500)),
     "nested deeper"),
    ("problem: p\nproblem: q\n", "duplicate key 'problem' (lines 1 and 2)"),
    ("problem: p\nfixed: {1: 2}\n", "a key must be a name"),
    ("problem: p\nfixed: {? [a]: 2}\n", "a key must be a name"),
    ("problem: p\nfixed: !!python/object:os.system {}\n", "not valid YAML"),
    ("problem: p\n---\nproblem: q\n", "not valid YAML"),
    ("- a\n- b\n", "a run file is a mapping"),
    ("", "a run file is a mapping"),
    ("problem: p\ntitle: \x07\n", "line 2: not valid YAML"),
])
def test_bad_yaml(tmp_path, content, words):
    refused(tmp_path, content, words=[words])


def test_duplicate_keys_name_both_lines(tmp_path):
    text = BASE.replace("    locate: {parameter: eps, direction: up}\n  - name: cs2",
                        "    locate: {parameter: eps, direction: up}\n    kind: adding_sliding\n"
                        "  - name: cs2", 1)
    refused(tmp_path, text, 14, "branches[0].kind", ["duplicate key 'kind' (lines 11 and 14)"])


@pytest.mark.parametrize("content, words", [
    (b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR", "binary file"),
    ("problem: caf\u00e9\n".encode("latin-1"), "line 1: not UTF-8 text (byte 0xe9)"),
    ("problem: p\n".encode("utf-16"), "UTF-16"),
    (b"problem: p\n# " + b"x" * (1 << 20), "larger than 1024 KiB"),
])
def test_files_that_are_not_utf8_yaml(tmp_path, content, words):
    refused(tmp_path, content, words=[words])


def test_a_folder_is_not_a_run_file(tmp_path):
    with pytest.raises(VdbvpError, match="not a regular file"):
        load_run(tmp_path)


def test_utf8_with_bom_is_fine(tmp_path):
    (tmp_path / "bom.yaml").write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    assert load_run(tmp_path / "bom.yaml").problem == "bad"


def test_lines_never_walk_the_expanded_tree(tmp_path):
    """A document with many shared aliases: lines come from the node tree, on demand."""
    text = "problem: p\nbase: &b {x: 1}\n" + "".join(f"k{k}: *b\n" for k in range(2000))
    (tmp_path / "a.yaml").write_text(text)
    t0 = time.process_time()          # CPU: other jobs on the machine do not count
    doc = read_yaml(tmp_path / "a.yaml")
    assert doc.line(("k1999", "x")) == 2 and doc.line(("k1999",)) == 2002
    assert time.process_time() - t0 < 1.0


# ---------------------------------------------------------------- systems
MODEL = '''
"""A damped oscillator on a belt: the friction oscillator under another name."""
from vdbvp.systems.friction_oscillator import make_friction_oscillator

def make():
    return make_friction_oscillator()

NOT_A_SYSTEM = 42

def broken():
    raise RuntimeError("the factory failed")
'''

OWN = """\
problem: own
system: "{ref}"
fixed: {{k: 1, c: 0.1, A: 1}}
plane:
  x: {{name: mu, min: 0.1, max: 0.9}}
  y: {{name: eps, min: 0.1, max: 0.9}}
discover: {{grid: [4, 4]}}
"""


def test_system_by_import_path_beside_the_run_file(tmp_path):
    (tmp_path / "belt_model_h2.py").write_text(MODEL)
    text = OWN.format(ref="belt_model_h2:make").replace("name: eps", "name: k").replace(
        "{k: 1, ", "{")
    (tmp_path / "own.yaml").write_text(text)
    before = list(sys.path)
    cfg = load_run(tmp_path / "own.yaml")
    assert sys.path == before                       # the folder was on sys.path for the import only
    assert isinstance(cfg.system, HybridSystem) and cfg.system.name == "friction_oscillator"
    assert cfg.system_ref == "belt_model_h2:make"
    assert cfg.plane.names == ("mu", "k")


def test_unknown_parameter_lists_the_systems_parameters(tmp_path):
    refused(tmp_path, OWN.format(ref="friction_oscillator"), 6, "plane.y.name",
            ["unknown parameter 'eps' (parameters: k, c, A, mu)"])
    refused(tmp_path, OWN.format(ref="friction_oscillator").replace("{k: 1", "{eps: 1"), 3,
            "fixed.eps", ["unknown parameter 'eps' (parameters: k, c, A, mu)"])


@pytest.mark.parametrize("ref, words", [
    ("belt", "unknown system 'belt' (built-in: vds, friction_oscillator"),
    ("no_such_module_h2:make", "cannot import no_such_module_h2 (ModuleNotFoundError"),
    ("belt_model_h2:missing", "has no attribute 'missing'"),
    ("belt_model_h2:NOT_A_SYSTEM", "is a int, not a HybridSystem"),
    ("belt_model_h2:broken", "broken() failed: RuntimeError: the factory failed"),
    ("syntax_h2:make", "cannot import syntax_h2 (SyntaxError"),
    ("a:b:c", "an import path is 'package.module:attr'"),
])
def test_bad_system_references(tmp_path, ref, words):
    (tmp_path / "belt_model_h2.py").write_text(MODEL)
    (tmp_path / "syntax_h2.py").write_text("def make(:\n")
    refused(tmp_path, OWN.format(ref=ref), 2, "system", [words])


def test_resolve_and_the_registry():
    assert set(SYSTEMS) >= {"vds", "friction_oscillator"}
    assert resolve("vds").parameter_names == ["eps", "alpha", "phi"]
    assert resolve("vdbvp.systems.vds:make_vds").parameter_names == ["eps", "alpha", "phi"]
    assert resolve("vdbvp.systems.vds:VDS").name == "vds"
    own = resolve("friction_oscillator")
    assert resolve(own) is own
    for bad in ("", None, "vds:"):
        with pytest.raises(SystemRefError):
            resolve(bad)
    info = {i.name: i for i in builtin()}
    vds = info["vds"]
    assert vds.description.startswith("The vibration-driven system with dry friction")
    assert [(p.name, p.domain) for p in vds.parameters] == [
        ("eps", "(0, 1)"), ("alpha", "[0, 1]"), ("phi", "any real (periodic, period 6.28319)")]
    assert [s.name for s in vds.states] == ["v", "t"]
    assert vds.modes == ("stick", "forward", "backward")
    assert info["friction_oscillator"].as_dict()["parameters"][3]["name"] == "mu"
