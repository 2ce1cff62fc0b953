"""underact export: the C of every finite-time design and LQR compiles cleanly; it equals the
library's compiled law on the engine's recorded readings; compiled into its own process it
balances the rig simulation as the engine's rig loop does (software in the loop); and its
interface behaves as docs/deploy.md says. The engine runs on the scalar path (one run per
simulate, or lanes=1)."""

import ast
import json
import re
import shutil
import subprocess

import pytest

from underact.cli import main
from underact.controllers.files import make_controller
from underact.errors import ConfigError
from underact.export import compare_with_engine, compile_export, export_c, sil_outcomes
from underact.export import translate as tr
from underact.loops import RigLoop
from underact.registry import plant_entry

CC = shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine")

RIG_PLANTS = ("qube-servo-2", "rotpen", "cart-pole")
DESIGNS = ("hardware", "tuned", "tuned-nominal", "paper", "backstepping", "lqr")


def _export(tmp_path, plant, design, **kw):
    ex = export_c(make_controller(design, plant), plant, RigLoop(), **kw)
    d = tmp_path / f"{plant}_{design}"
    ex.write(d)
    return ex, d, compile_export(d, ex.prefix, extra=("-pedantic",))


@pytest.mark.parametrize("plant", RIG_PLANTS)
def test_every_design_compiles_self_contained(tmp_path, plant):
    for design in DESIGNS:
        try:
            ctrl = make_controller(design, plant)
        except ConfigError:  # a preset the plant has no data for (e.g. no hardware poles)
            continue
        ex = export_c(ctrl, plant, RigLoop(), prefix="rig")
        d = tmp_path / design
        ex.write(d)
        compile_export(d, "rig", extra=("-pedantic",))
        src = (d / "rig.c").read_text()
        # nothing beyond <math.h>, no heap, no mutable file-scope state
        assert re.findall(r"#include\s+(\S+)", src) == ['"rig.h"', "<math.h>"]
        assert re.findall(r"#include\s+(\S+)", (d / "rig.h").read_text()) == []
        assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", src)
        assert not re.search(r"^static (?!const|inline|int|double|void)", src, re.M)
        assert not re.search(r"^static double\s+\w+\s*\[", src, re.M)
        # the paper's equations cited where the hooks cite them
        if design != "lqr":
            assert "eq. 51" in src and "eq. (55)" in src and "eq. 14" in src


@pytest.mark.parametrize("plant,design", [
    ("qube-servo-2", "hardware"), ("qube-servo-2", "lqr"), ("cart-pole", "hardware"),
    pytest.param("qube-servo-2", "tuned", marks=pytest.mark.slow),
    pytest.param("rotpen", "hardware", marks=pytest.mark.slow)])
def test_c_equals_the_library_law_on_recorded_readings(tmp_path, plant, design):
    ex, d, exe = _export(tmp_path, plant, design)
    x0 = plant_entry(plant).scenario("near-upright").x0
    r = compare_with_engine(ex, exe, x0, t_final=10.0)
    assert r["samples"] == 5000 and r["statuses"] == [0]
    assert r["max_rel_u"] <= 1e-12 and r["max_rel_volts"] <= 1e-12, r


def test_a_wrong_sign_in_the_translation_is_caught(tmp_path, monkeypatch):
    """The comparison can fail: a translator that writes '+' for '-' gives a C whose commands
    differ from the library's far beyond round-off (and which still compiles)."""
    monkeypatch.setitem(tr._Function._BIN, ast.Sub, "+")
    ex, d, exe = _export(tmp_path, "qube-servo-2", "lqr")
    x0 = plant_entry("qube-servo-2").scenario("near-upright").x0
    r = compare_with_engine(ex, exe, x0, t_final=1.0)
    assert r["max_rel_u"] > 1e-3


@pytest.mark.parametrize("design,scenario", [("hardware", "near-upright"), ("lqr", "tilted")])
def test_software_in_the_loop_balances_as_the_engine_does(tmp_path, design, scenario):
    ex, d, exe = _export(tmp_path, "qube-servo-2", design)
    x0 = plant_entry("qube-servo-2").scenario(scenario).x0
    rows = sil_outcomes(ex, exe, x0, n_sampled=4, seed=1, t_final=10.0)
    assert len(rows) == 5 and rows[0]["rig"] == "nominal"
    for r in rows:
        assert r["sil_balanced"] == r["engine_balanced"], r
    if design == "hardware":
        assert all(r["sil_balanced"] for r in rows)
        # the same run to about a count of the pendulum's encoder (3.1e-3 rad)
        assert max(r["max_abs_dq_u"] for r in rows) < 0.02


def _driver(tmp_path, d, prefix, body):
    c = tmp_path / "drive.c"
    c.write_text(f'#include <stdio.h>\n#include "{prefix}.h"\nint main(void) {{\n{body}\n}}\n')
    exe = tmp_path / "drive"
    r = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{d}", str(c),
                        str(d / f"{prefix}.c"), "-lm", "-o", str(exe)], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    return subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()


def test_a_fault_is_latched_until_reset(tmp_path):
    ex, d, _ = _export(tmp_path, "qube-servo-2", "hardware", prefix="qc")
    # 600 counts of 2 pi / 2048 rad: the pendulum at 105 degrees, outside |q_u| < 90 degrees
    out = _driver(tmp_path, d, "qc", """
    qc_state s; double v = 1.0; long ok[2] = {0, 10}, far[2] = {0, 600}; int st;
    qc_init(&s);
    st = qc_step(&s, 0.0, ok, &v); printf("%d %g\\n", st, v);
    st = qc_step(&s, 0.002, far, &v); printf("%d %g\\n", st, v);
    st = qc_step(&s, 0.004, ok, &v); printf("%d %g\\n", st, v);
    qc_reset(&s);
    st = qc_step(&s, 0.0, ok, &v); printf("%d %ld\\n", st, s.samples);
    printf("%d\\n", QC_STATUS_DOMAIN);
    return 0;""")
    st0, v0, st1, v1, st2, v2, st3, n3, dom = out
    assert st0 == "0" and float(v0) != 0.0
    assert st1 == dom == "1" and float(v1) == 0.0
    assert st2 == dom and float(v2) == 0.0  # latched: 0 V until reset
    assert st3 == "0" and n3 == "1"


def test_cli_export_writes_files_and_record(tmp_path, capsys):
    out = tmp_path / "exp"
    assert main(["export", "hardware", "--plant", "qube-servo-2", "--out", str(out),
                 "--prefix", "qube_ft"]) == 0
    text = capsys.readouterr().out
    assert "500 Hz, 20 RK4 steps" in text and "finite_time._law" in text
    rec = json.loads((out / "export.json").read_text())
    assert rec["files"] == ["qube_ft.h", "qube_ft.c", "qube_ft_sil.c"]
    assert rec["substeps"] == 20 and rec["loop"]["name"] == "rig" and rec["version"]
    assert rec["controller"]["kind"] == "finite-time"
    compile_export(out, "qube_ft")


@pytest.mark.parametrize("argv,needle", [
    (["export", "hardware", "--loop", "ideal"], "exported for the rig loop"),
    (["export", "lqr", "--plant", "inertia-wheel"], "names no motor or encoders"),
    (["export", "no-such-design"], "no-such-design"),
    (["export", "lqr", "--sensor-noise", "0.01", "0.01"], "--sensor-noise"),
    (["export", "lqr", "--prefix", "9lives"], "--prefix"),
    (["export", "lqr", "--rate", "300"], "--rate"),
])
def test_cli_export_bad_input(tmp_path, capsys, argv, needle):
    code = main(argv + ["--out", str(tmp_path / "x")])
    assert code != 0
    assert needle in capsys.readouterr().err
