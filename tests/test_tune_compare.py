import json

import numpy as np
import pytest

from underact.analysis.tune import design_from_params, poles_from_bandwidth, score_design, tune
from underact.cli import main
from underact.controllers.design import linear_analog_poles
from underact.controllers.files import load_design, make_controller
from underact.controllers.presets import preset_design
from underact.registry import plant_entry, plant_params


def test_poles_from_bandwidth():
    np.testing.assert_allclose(poles_from_bandwidth(2.0, 3.0, 4), [-2, -6, -18, -54])
    d = design_from_params(2.0, 3.0, 1e-3, preset_design("tuned", plant_entry("qube-servo-2")))
    np.testing.assert_allclose(np.sort(linear_analog_poles(d.beta).real), [-54, -18, -6, -2],
                               rtol=1e-8)
    with pytest.raises(ValueError, match="spread"):
        poles_from_bandwidth(1.0, 0.5, 4)


def test_tune_small_budget_no_worse_than_start(tmp_path):
    res = tune(["near-upright"], u_max=0.5, budget=6, seed=3, t_final=4.0)
    assert res.evaluations == 6
    assert res.score <= res.start_score
    again, _ = score_design(res.design, "qube-servo-2", ["near-upright"], u_max=0.5, dt=1e-4,
                            t_final=4.0)
    assert again == pytest.approx(res.score)
    same = tune(["near-upright"], u_max=0.5, budget=6, seed=3, t_final=4.0)
    assert same.params == res.params  # seeded: reproducible


def test_tune_with_saturation():
    res = tune(["near-upright"], u_max=0.05, budget=3, seed=1, t_final=3.0, saturate=True)
    best = min(res.history, key=lambda h: h["score"])
    assert best["peak_abs_u"] <= 0.05 + 1e-12
    assert best["saturated_fraction"][0] > 0
    with pytest.raises(ValueError, match="saturate"):
        tune(["near-upright"], budget=2, saturate=True)


def test_cli_tune_writes_a_design_that_run_accepts(tmp_path, capsys):
    out = tmp_path / "mine.toml"
    assert main(["tune", "near-upright", "--u-max", "0.5", "--budget", "3", "--t-final", "3",
                 "--out", str(out)]) == 0
    d = load_design(out)
    assert d["kind"] == "finite-time" and len(d["beta"]) == 4
    ctrl = make_controller(str(out), "qube-servo-2", plant_params("qube-servo-2"))
    assert ctrl.name == "mine"
    capsys.readouterr()
    assert main(["run", "near-upright", "--controller", str(out), "--t-final", "3"]) == 0
    assert "mine" in capsys.readouterr().out


def test_cli_compare(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "near-upright", "--plant", "qube-servo-2", "--t-final", "4",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for name in ("tuned", "paper", "lqr", "backstepping", "sliding-mode"):
        assert name in text
    data = json.loads((out / "compare.json").read_text())
    runs = data["runs"]
    assert len(runs) == 6
    keys = {"plant", "ise_theta", "ise_phi", "residual_theta", "residual_phi", "settled",
            "settling_time_s", "peak_abs_u", "control_energy", "final_theta_hat_norm",
            "diverged", "divergence_time_s", "divergence_reason", "dt", "t_final"}
    for r in runs:
        assert keys <= set(r)
    assert {r["controller"] for r in runs} == {"tuned", "tuned-nominal", "paper", "lqr",
                                               "backstepping", "sliding-mode"}
    assert (out / "compare.csv").read_text().startswith("plant,scenario,controller")
    assert (out / "decay.png").stat().st_size > 10_000
    assert (out / "overlay_qube-servo-2_near-upright.png").exists()


def test_wilson_interval_against_the_formula():
    from underact.analysis.stats import wilson_interval

    lo, hi = wilson_interval(8, 10)
    z = 1.959963984540054
    p, n = 0.8, 10
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    assert lo == pytest.approx(centre - half, rel=1e-9)
    assert hi == pytest.approx(centre + half, rel=1e-9)


def test_robust_tune_scores_over_common_draws(tmp_path):
    """--robust: the same draws for every candidate; the score ranks the Wilson lower bound
    first; the design file records the uncertainty it was made for."""
    from underact.analysis.tune import RobustSet, score_robust

    rs = RobustSet(spread=0.2, n_plants=8, seed=4)
    d = preset_design("tuned", plant_entry("qube-servo-2"))
    a, info = score_robust(d, "qube-servo-2", ["near-upright"], rs, u_max=None, dt=1e-4,
                           t_final=3.0)
    b, _ = score_robust(d, "qube-servo-2", ["near-upright"], rs, u_max=None, dt=1e-4,
                        t_final=3.0)
    assert a == b and info["runs"] == 8
    assert 100 * (1 - info["wilson_low"]) <= a <= 100 * (1 - info["wilson_low"]) + 8.0
    out = tmp_path / "robust.toml"
    assert main(["tune", "near-upright", "--robust", "--plants", "6", "--budget", "2",
                 "--t-final", "3", "--out", str(out)]) == 0
    import tomllib

    meta = tomllib.loads(out.read_text())["meta"]
    assert meta["designed_for"]["spread"] == 0.2 and meta["designed_for"]["n_plants"] == 6
    assert 0 <= meta["designed_for"]["wilson_low"] <= meta["designed_for"]["success_rate"]
    with pytest.raises(ValueError, match="uncertainty"):
        RobustSet(spread=1.0)
