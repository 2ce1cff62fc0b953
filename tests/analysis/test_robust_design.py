"""Robust design against the input leak: a_factor, the a-ratio box, tune --robust, analyze.

The leak (docs/robustness.md): with the controller's normal form built on a_design, the
true plant's z_2' has the input term m l L (a_true - a_design) / Delta. Checked here against
the plant's own dynamics, not against the controller's code.
"""

import itertools
import json

import numpy as np
import pytest

import underact as ua
from underact.analysis.robustness import a_ratio_range
from underact.analysis.tune import RobustSet, tune
from underact.cli import main
from underact.controllers.files import controller_from_dict, load_design, save_design
from underact.controllers.finite_time import FiniteTimeController, FiniteTimeDesign
from underact.controllers.presets import preset_design
from underact.errors import ConfigError
from underact.plants import RotaryPendulum
from underact.registry import plant_for


def _a_formula(p) -> float:
    return (p.J + p.m * p.l**2) / (p.m * p.l * p.L)


def test_a_ratio_range_is_the_extreme_over_the_box(qube):
    """a = J/(m l L) + l/L is monotone in m, J, L and convex in l, so on the QUBE's box both
    extremes sit at vertices; computed here from the formula, independently of the plant."""
    lo, hi = a_ratio_range(qube, 0.2)
    fields = ("m", "l", "J", "L", "I")
    vals = [_a_formula(qube.perturbed(**dict(zip(fields, f, strict=True))))
            for f in itertools.product((0.8, 1.2), repeat=5)]
    a0 = _a_formula(qube)
    assert hi == pytest.approx(max(vals) / a0, rel=1e-9)
    assert lo == pytest.approx(min(vals) / a0, rel=1e-9)
    draws = ua.random_plants(qube, 500, spread=0.2, seed=5)
    r = np.array([_a_formula(p) / a0 for p in draws])
    assert lo <= r.min() and r.max() <= hi
    assert a_ratio_range(qube, 0.0) == (1.0, 1.0)
    with pytest.raises(ConfigError, match="spread"):
        a_ratio_range(qube, 1.5)


def test_leak_into_z2_follows_a_true_minus_a_design(qube):
    """d z_2'/du through the controller's normal form equals m l L (a_true - a_design)/Delta
    at upright (Delta = (J + m l^2)(I + m L^2) - (m l L)^2), for both signs."""
    x = np.zeros(4)
    for k, p in enumerate(ua.random_plants(qube, 20, spread=0.2, seed=2)):
        factor = (0.9, 1.0, 1.3)[k % 3]
        ctrl = FiniteTimeController(
            preset_design("tuned", ua.plant_entry("qube-servo-2")).with_(a_factor=factor),
            qube, warn=False)
        nf = ctrl.normal_form
        assert nf.a == pytest.approx(factor * _a_formula(qube), rel=1e-12)
        plant = plant_for(p)
        d1 = nf.normal_derivative(x, plant.dynamics(0.0, x, 1.0))
        d0 = nf.normal_derivative(x, plant.dynamics(0.0, x, 0.0))
        leak = d1[1] - d0[1]
        delta = (p.J + p.m * p.l**2) * (p.I + p.m * p.L**2) - (p.m * p.l * p.L) ** 2
        expected = p.m * p.l * p.L * (_a_formula(p) - nf.a) / delta
        assert leak == pytest.approx(expected, rel=1e-6, abs=1e-9)


def test_a_factor_field(qube_entry, qube, tmp_path):
    d = preset_design("tuned", qube_entry).with_(a_factor=1.3)
    with pytest.raises(ConfigError, match="a_factor"):
        d.with_(a_factor=0.0)
    with pytest.raises(ConfigError, match="a_factor"):
        d.with_(a_factor=float("nan"))
    assert FiniteTimeDesign.from_dict(d.to_dict()) == d
    path = save_design(tmp_path / "d.toml", d)
    c = controller_from_dict(load_design(path), qube)
    assert c.normal_form.a == pytest.approx(1.3 * qube.a)
    # the nominal plant's own normal form is untouched
    assert RotaryPendulum(qube).normal_form().a == pytest.approx(qube.a)


def test_a_factor_at_the_worst_case_removes_the_limit_cycles(qube_entry, qube):
    """The 16 draws (of 300) with the largest a_true/a_nom: the design tuned on the nominal
    plant ends most of them in a limit cycle near upright (not settled, not diverged); the
    same gains with a_factor at the box's largest ratio settle every one."""
    draws = ua.random_plants(qube, 300, spread=0.2, seed=1)
    ratio = np.array([p.a / qube.a for p in draws])
    worst = [draws[i] for i in np.argsort(ratio)[-16:]]
    assert ratio.max() > 1.3
    x0 = np.tile([0.0, 0.0, 0.2, 0.0], (16, 1))
    old = FiniteTimeController(preset_design("tuned-nominal", qube_entry), qube, warn=False)
    t_old = ua.simulate(worst, old, x0, t_final=8.0, stop_on_settle=True)
    hi = a_ratio_range(qube, 0.2)[1]
    fixed = FiniteTimeController(preset_design("tuned-nominal", qube_entry).with_(a_factor=hi),
                                 qube, warn=False)
    t_new = ua.simulate(worst, fixed, x0, t_final=8.0, stop_on_settle=True)
    assert np.sum(~t_old["settled"] & ~t_old["diverged"]) >= 12
    assert np.all(t_new["settled"])


def test_tune_searches_a_factor_from_the_worst_case(qube):
    with pytest.raises(ConfigError, match="robust"):
        tune(["near-upright"], budget=1, a_factor="search")
    with pytest.raises(ConfigError, match="a_factor"):
        tune(["near-upright"], budget=1, a_factor="best")
    robust = RobustSet(spread=0.2, n_plants=3, seed=4)
    res = tune(["near-upright"], budget=5, t_final=3.0, robust=robust, a_factor="search")
    a = [h["a_factor"] for h in res.history]
    assert a[0] == pytest.approx(a_ratio_range(qube, 0.2)[1])
    assert min(a) < a[0]  # the initial simplex steps below the worst case
    assert res.design.a_factor == pytest.approx(res.params["a_factor"])
    fixed = tune(["near-upright"], budget=1, t_final=3.0, a_factor=1.1)
    assert fixed.design.a_factor == pytest.approx(1.1)


def test_cli_analyze(tmp_path, capsys):
    out = tmp_path / "an"
    assert main(["analyze", "near-upright", "--controller", "tuned-nominal", "--controller",
                 "lqr", "--plants", "6", "--t-final", "3", "--out", str(out),
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "tuned-nominal" in text and "lqr" in text and "analog unstable" in text
    doc = json.loads((out / "analysis.json").read_text())
    assert doc["uncertainty"]["n_plants"] == 6
    assert [c["controller"] for c in doc["controllers"]] == ["tuned-nominal", "lqr"]
    o = doc["controllers"][0]["outcomes"][0]
    assert o["settled"] + o["diverged"] + o["neither"] == 6
    assert 0 <= o["wilson_low"] <= o["success_rate"] <= o["wilson_high"] <= 1
    rows = (out / "draws.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 12 and rows[0].startswith("controller,draw,a_ratio,abscissa")
    assert (out / "abscissa_vs_a.png").stat().st_size > 10_000
    bad = tmp_path / "bad"
    assert main(["analyze", "--controller", "nope", "--out", str(bad)]) == 2
    assert not bad.exists()
    assert main(["analyze", "upside-down", "--out", str(bad)]) == 2
    assert not bad.exists()


def test_linear_analog_of_the_adaptive_design_at_its_limit(qube_entry, qube):
    """The default adapts a: linearised with a_hat frozen at each plant's own a, its tau = 0
    analog is Hurwitz on all 300 draws and all 32 vertices at +-20 %, where the same gains
    with a fixed at a_nom are unstable on 47 draws (the leak's side, a_true > a_nom)."""
    from underact.analysis.robustness import linear_analog_report
    from underact.controllers.files import make_controller

    draws = ua.random_plants(qube, 300, spread=0.2, seed=1)
    adapt = linear_analog_report(qube, make_controller("tuned", "qube-servo-2"), draws)
    fixed = linear_analog_report(qube, make_controller("tuned-nominal", "qube-servo-2"),
                                 draws)
    assert "a_hat frozen at each plant's a" in adapt.linearised
    assert adapt.n_unstable == 0 and adapt.n_unstable_vertices == 0
    assert fixed.n_unstable == 47
    bad = ~fixed.hurwitz
    assert np.all(fixed.a_ratio[bad] > 1.0)
    # on the nominal plant the two coincide (a_hat = a_nom)
    np.testing.assert_allclose(adapt.nominal_eigenvalues, fixed.nominal_eigenvalues,
                               rtol=1e-6)


def test_cli_tune_a_options(tmp_path, capsys):
    """Bad --a-factor / --a-estimator values are refused with exit 2, nothing written."""
    out = tmp_path / "d.toml"
    for argv, msg in ((["--a-factor", "-1"], "--a-factor"), (["--a-factor", "best"], "--a-factor"),
                      (["--a-factor", "search"], "--robust"),
                      (["--a-estimator", "-5"], "--a-estimator")):
        try:
            rc = main(["tune", "near-upright", "--budget", "1", "--out", str(out), *argv])
        except SystemExit as exc:  # argparse's one-line error
            rc = exc.code
        assert rc == 2
        assert msg in capsys.readouterr().err
        assert not out.exists()
    assert main(["tune", "near-upright", "--budget", "1", "--t-final", "2", "--a-estimator",
                 "50", "--out", str(out)]) == 0
    d = load_design(out)
    assert d["a_estimator"] == 50.0 and "a_bounds" in d
    c = controller_from_dict(d, ua.plant_params("qube-servo-2"))
    assert c.adapts_a
