"""The figures show the part of the run that matters, with readable scales."""

import matplotlib.pyplot as plt
import numpy as np
import pytest

from underact.plotting import (
    figure_finite_time,
    figure_overlay,
    figure_states,
    figure_z_and_control,
    time_window,
)
from underact.scenarios import run_scenario


@pytest.fixture(scope="module")
def runs():
    return {"tuned": run_scenario("near-upright", controller="tuned", t_final=4.0),
            "paper": run_scenario("near-upright", controller="paper", t_final=4.0),
            "lqr": run_scenario("near-upright", controller="lqr", t_final=4.0),
            "neither": run_scenario("paper-2", controller="tuned", t_final=4.0)}


def test_time_window(runs):
    tuned, paper, neither = runs["tuned"], runs["paper"], runs["neither"]
    assert tuned.metrics.settled and paper.metrics.diverged and not neither.metrics.settled
    assert time_window([tuned]) == pytest.approx(tuned.metrics.settling_time_s + 1.0)
    assert time_window([paper]) == pytest.approx(1.5 * paper.metrics.divergence_time_s)
    assert time_window([tuned, paper]) == pytest.approx(time_window([tuned]))
    assert time_window([tuned, neither]) == pytest.approx(4.0)


def test_states_figure_of_a_settled_and_a_diverged_run(runs):
    fig = figure_states(runs["tuned"], "Fig. 2")
    axes = fig.axes
    assert [a.get_ylabel() for a in axes] == ["θ (rad)", "φ (rad)", "u (N·m)", "‖Θ̂‖"]
    assert axes[0].get_xlim() == pytest.approx((0.0, time_window([runs["tuned"]])))
    assert "first" in fig._suptitle.get_text()
    # the Theta_hat panel is the RBF weights only, not the estimator of a that follows them
    r = runs["tuned"]
    assert r.n_weights == 82 and r.theta_hat.shape[1] > 82
    np.testing.assert_allclose(axes[3].lines[0].get_ydata(),
                               np.linalg.norm(r.theta_hat[:, :82], axis=1))
    plt.close(fig)
    fig = figure_states(runs["paper"], "Fig. 2")
    lo, hi = fig.axes[0].get_xlim()
    assert lo == 0.0 and hi == pytest.approx(1.5 * runs["paper"].metrics.divergence_time_s)
    assert "diverged" in fig._suptitle.get_text()
    assert fig.axes[0].lines[0].get_marker() == "o"  # one stored sample is still drawn
    plt.close(fig)


def test_overlay_scales_u_to_the_runs_that_did_not_diverge(runs):
    group = {k: runs[k] for k in ("tuned", "paper", "lqr")}
    fig = figure_overlay(group, "near-upright")
    u_ax, logu_ax = fig.axes[2], fig.axes[3]
    top = max(np.max(np.abs(runs[k].u)) for k in ("tuned", "lqr"))
    assert u_ax.get_ylim()[1] == pytest.approx(1.15 * top, rel=0.05)
    assert u_ax.get_ylim()[1] < np.max(np.abs(runs["paper"].u))
    assert logu_ax.get_yscale() == "log" and len(logu_ax.get_yticklabels()) <= 12
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any(lb.startswith("paper (diverged at") for lb in labels)
    styles = {ln.get_linestyle() for ln in fig.axes[0].lines if len(ln.get_xdata()) > 1}
    assert len(styles) >= 2  # coincident curves are told apart
    plt.close(fig)


def test_finite_time_axis_fits_the_data(runs):
    fig = figure_finite_time({"near-upright, tuned": runs["tuned"]})
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    n = np.linalg.norm(runs["tuned"].x[:, [0, 2]], axis=1)
    assert lo <= n[n > 1e-16].min() and lo >= n[n > 1e-16].min() / 10.01
    assert hi >= n.max()
    plt.close(fig)


def test_fig5_has_units_per_coordinate(runs):
    fig = figure_z_and_control(runs["tuned"], "Fig. 5")
    labels = [a.get_ylabel() for a in fig.axes]
    assert labels[:4] == ["z1 (rad)", "z2 (rad/s)", "z3 (rad)", "z4 (rad/s)"]
    assert labels[5] == "‖Θ̂‖"
    plt.close(fig)


def test_decay_keeps_each_controllers_style_across_panels():
    """A plant without one of the controllers (the inertia wheel has no tuned-nominal) must
    not shift the others' colours between panels."""
    import matplotlib.pyplot as plt

    import underact as ua
    from underact.plotting import figure_decay

    a = ua.run_scenario("near-upright", plant="qube-servo-2", controller="tuned", t_final=0.05)
    b = ua.run_scenario("near-upright", plant="qube-servo-2", controller="lqr", t_final=0.05)
    fig = figure_decay({"one": {"tuned": a, "lqr": b}, "two": {"lqr": b}})
    colour = [{ln.get_label(): ln.get_color() for ln in ax.get_lines()} for ax in fig.axes]
    assert colour[0]["lqr"] == colour[1]["lqr"] != colour[0]["tuned"]
    plt.close(fig)
