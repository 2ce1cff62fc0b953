"""The loop a study runs in (underact.loops): the rig's spread against its definition, its
per-run parts, the rig's observers against the trajectory, and a Monte Carlo study on the rig.

Engine path: the scalar path (``lanes=1``) where a comparison is bit for bit; the study
runs on this machine's automatic path and asserts nothing path-dependent.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from underact.analysis.montecarlo import MonteCarloSpec, read_runs, run_montecarlo, summarize
from underact.controllers.files import make_controller
from underact.errors import ConfigError
from underact.loops import IdealLoop, RigLoop, RigRange, loop_from_dict, make_loop, rig_streams
from underact.observers.rig import Balanced, TrackLimit
from underact.registry import plant_entry
from underact.simulation.simulate import simulate

QUBE = "qube-servo-2"


def test_a_rig_range_draws_its_law_on_its_interval():
    u = np.linspace(0.0, 1.0, 11)
    lin = RigRange("motor", "Rm", 0.9, 1.25)
    log = RigRange("plant", "Dr", 5e-6, 1.5e-3, mode="value", law="log-uniform")
    assert [lin.draw(x) for x in (0.0, 1.0)] == pytest.approx([0.9, 1.25])
    assert [log.draw(x) for x in (0.0, 1.0)] == pytest.approx([5e-6, 1.5e-3])
    # log-uniform: the midpoint of the unit interval is the geometric mean
    assert log.draw(0.5) == pytest.approx(math.sqrt(5e-6 * 1.5e-3))
    assert np.all(np.diff([log.draw(x) for x in u]) > 0)


@pytest.mark.parametrize("kw, field", [({"law": "normal"}, "law"), ({"mode": "set"}, "mode"),
                                       ({"part": "gearbox"}, "part"), ({"low": -1.0}, "low"),
                                       ({"low": 2.0}, "low")])
def test_a_bad_rig_range_names_its_field(kw, field):
    args = {"part": "motor", "field": "Rm", "low": 0.9, "high": 1.1, **kw}
    with pytest.raises(ConfigError, match=field):
        RigRange(**args)


def test_a_runs_rig_draw_depends_on_its_run_id_alone():
    whole = rig_streams(5, np.arange(6), 6, 3)
    alone = rig_streams(5, [3], 6, 3)
    assert np.array_equal(whole[3], alone[0])
    assert len({tuple(r) for r in whole}) == 6  # every run its own
    assert np.all((whole[:, :3] >= 0) & (whole[:, :3] < 1))
    seeds = whole[:, 3]
    assert np.all(seeds == np.floor(seeds)) and seeds.max() < 2**52  # exact as float64
    # not the numbers of a run's random start and disturbance (the first child of its
    # stream, draw_extras): the rig and the start are drawn independently
    first = np.random.default_rng(np.random.SeedSequence(5).spawn(6)[3].spawn(1)[0])
    assert not np.allclose(whole[3, :3], first.random(3))


def test_the_rig_builds_each_run_from_the_entrys_spread():
    entry = plant_entry(QUBE)
    rig = RigLoop()
    n = 40
    mech = [{"I": 1.1, "m": 0.9}] * n
    lr = rig.runs(entry, entry.params(), mech, np.arange(n), seed=2, n_total=n,
                  t_final=1.0)
    base = entry.params(damping=True, model="rigid")
    spread = {f"rig_{r.part}_{r.field}": r for r in entry.rig_spread}
    assert set(lr.draws[0]) == set(spread)
    for p, d, els, s in zip(lr.plants, lr.draws, lr.elements, lr.sensors, strict=True):
        assert p.model == "rigid"
        assert p.m == pytest.approx(base.m * 0.9)
        # the mechanical factor, then the rig's factor on the arm's inertia
        assert p.I == pytest.approx(base.I * 1.1 * d["rig_plant_I"])
        assert (p.Dr, p.Dp) == (d["rig_plant_Dr"], d["rig_plant_Dp"])
        for key, r in spread.items():
            assert r.low <= d[key] <= r.high
        hold, motor = els
        assert hold.period == pytest.approx(1 / 500)
        assert motor.nominal == entry.motor  # the command is converted by the datasheet motor
        assert motor.true.Rm == pytest.approx(entry.motor.Rm * d["rig_motor_Rm"])
        assert motor.true.kt == motor.true.km == pytest.approx(entry.motor.kt *
                                                               d["rig_motor_kt"])
        assert s.resolution == tuple(entry.encoder_resolution)
    assert len({s.seed for s in lr.sensors}) == n
    # the draws cover the ranges: log-uniform I factor on both sides of its geometric mean
    f_i = np.array([d["rig_plant_I"] for d in lr.draws])
    assert f_i.min() < 0.5 < f_i.max()
    # without the spread: the nominal unit
    lr0 = RigLoop(spread=False).runs(entry, entry.params(), [{}], [0], seed=2, n_total=1,
                                     t_final=1.0)
    assert lr0.plants[0] == base and lr0.elements[0][1].true == entry.motor


def test_a_loop_is_named_checked_and_stored():
    assert make_loop("ideal") == IdealLoop() == loop_from_dict(None)
    rig = make_loop("rig", rate=250.0, delay=1, noise_std=(1e-3, 2e-3))
    assert loop_from_dict(json.loads(json.dumps(rig.to_dict()))) == rig
    with pytest.raises(ConfigError, match="--loop"):
        make_loop("hil")
    with pytest.raises(ConfigError, match="--delay"):
        make_loop("rig", delay=2)
    with pytest.raises(ConfigError, match="--rate"):
        RigLoop(rate=300.0).period(1e-4)  # 1/300 s is not a whole number of steps
    with pytest.raises(ConfigError, match="no motor or encoders"):
        RigLoop().check_entry(plant_entry("inertia-wheel"))


@pytest.mark.slow  # a kernel of its own on the scalar path (in .ci/run)
@pytest.mark.engine_path
def test_per_run_elements_equal_each_run_alone():
    """Two runs with different motors in one batch: each is the run simulated by itself
    (scalar path, bit for bit)."""
    entry = plant_entry(QUBE)
    rig = RigLoop()
    lr = rig.runs(entry, entry.params(), [{}, {"I": 0.9}], [0, 1], seed=4, n_total=2,
                  t_final=0.3)
    assert lr.elements[0][1].true != lr.elements[1][1].true
    ctrl = make_controller("lqr", QUBE, entry.params())
    x0 = np.array([0.0, 0.0, 0.2, 0.0])
    kw = {"t_final": 0.3, "save_every": 50, "observers": lr.observers, "lanes": 1}
    both = simulate(lr.plants, ctrl, x0, sensor=lr.sensors, elements=lr.elements, **kw)
    for b in range(2):
        one = simulate(lr.plants[b], ctrl, x0, sensor=lr.sensors[b], elements=lr.elements[b],
                       **kw)
        assert np.array_equal(both.run(b).x, one.run(0).x)
        assert np.array_equal(both.run(b).u, one.run(0).u)
    assert not np.array_equal(both.run(0).u, both.run(1).u)
    with pytest.raises(ConfigError, match="expected one or 3 values, got 2"):
        simulate(lr.plants, ctrl, x0, elements=[lr.elements[0]] * 3, t_final=0.01)


@pytest.mark.slow  # a kernel of its own on the scalar path (in .ci/run)
@pytest.mark.engine_path
def test_balanced_and_the_track_limit_against_the_trajectory():
    """``balanced`` and ``balance_residual_*`` from the saved trajectory's last second; the
    track limit stops the run the first step past it (cart-pole, ideal state, scalar path)."""
    entry = plant_entry("cart-pole")
    nominal = entry.params()
    ctrl = make_controller("lqr", "cart-pole", nominal)
    x0 = np.array([0.0, 0.0, 0.2, 0.0])
    tf, dt = 3.0, 1e-4
    obs = (Balanced(tol=0.05), TrackLimit(1.0, index=0))
    r = simulate(nominal, ctrl, x0, observers=obs, t_final=tf, dt=dt, save_every=1,
                 lanes=1).run(0)
    last = r.t >= tf - 1.0
    assert r.metrics["balance_residual_theta"] == pytest.approx(np.abs(r.x[last, 2]).max(),
                                                                abs=1e-12)
    assert r.metrics["balance_residual_x"] == pytest.approx(np.abs(r.x[last, 0]).max(),
                                                            abs=1e-12)
    assert r.metrics["balanced"] and not r.metrics["track_limit_hit"]
    # the pendulum judges, not the cart: a tolerance between the two residuals
    rx, rth = r.metrics["balance_residual_x"], r.metrics["balance_residual_theta"]
    assert rx != rth
    mid = 0.5 * (rx + rth)
    m = simulate(nominal, ctrl, x0, observers=(Balanced(tol=mid),), t_final=tf, dt=dt,
                 lanes=1).run(0)
    assert m.metrics["balanced"] == (rth < mid)
    peak_x = float(np.abs(r.x[:, 0]).max())
    tight = (Balanced(tol=0.05), TrackLimit(0.5 * peak_x, index=0))
    s = simulate(nominal, ctrl, x0, observers=tight, t_final=tf, dt=dt, save_every=1,
                 lanes=1).run(0)
    first = r.t[np.argmax(np.abs(r.x[:, 0]) > 0.5 * peak_x)]
    assert s.metrics["track_limit_hit"]
    assert s.metrics["track_limit_time_s"] == pytest.approx(first, abs=1.5 * dt)
    assert s.t[-1] == pytest.approx(first, abs=1.5 * dt)  # the run stops there
    assert not s.metrics["balanced"] and not s.metrics["diverged"]
    # a tolerance below the residual: not balanced
    strict = simulate(nominal, ctrl, x0, observers=(Balanced(tol=0.5 * r.metrics[
        "balance_residual_theta"]),), t_final=tf, dt=dt, lanes=1).run(0)
    assert not strict.metrics["balanced"]


@pytest.mark.slow  # a rig kernel per controller on this machine's path (in .ci/run)
@pytest.mark.engine_path
def test_a_rig_study_stores_its_loop_draws_and_success(tmp_path):
    spec = MonteCarloSpec(plant=QUBE, scenario="near-upright", controllers=("hardware", "lqr"),
                          runs=4, levels=(0.2,), seed=3, t_final=1.5, chunk=4, loop="rig")
    run_montecarlo(spec, tmp_path)
    df = read_runs(tmp_path)
    assert set(df["loop"]) == {"rig"}
    assert df["success"].equals(df["balanced"].astype(bool))
    assert set(df["outcome"]) <= {"balanced", "diverged", "not balanced", "track limit"}
    a, b = (df[df["controller"] == c].set_index("run_id") for c in ("hardware", "lqr"))
    for col in [c for c in df.columns if c.startswith("rig_")]:  # the same rig for both
        assert a[col].equals(b[col])
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["spec"]["loop"]["name"] == "rig" and "balanced" in manifest["success"]
    s = summarize(df, order=("hardware", "lqr"))
    assert s[0]["success"] == "balanced" and s[0]["succeeded"] == int(a["balanced"].sum())
    # the stored configuration replays the run: the rig's sensor, elements and observers
    from underact.analysis.montecarlo import rerun_row

    stored, again, _ = rerun_row(tmp_path, 1, controller="lqr")
    assert stored["peak_abs_u"] == again["peak_abs_u"]
    # another loop in the same folder is another study
    with pytest.raises(ConfigError, match="another study"):
        run_montecarlo(dataclasses.replace(spec, loop="ideal"), tmp_path)


def test_the_rig_refuses_a_plant_without_hardware():
    with pytest.raises(ConfigError, match="--loop rig"):
        MonteCarloSpec(plant="inertia-wheel", scenario="near-upright", controllers=("lqr",),
                       runs=2, levels=(0.2,), loop="rig")


def test_an_ideal_study_keeps_its_criterion_and_says_its_loop(tmp_path):
    spec = MonteCarloSpec(plant=QUBE, scenario="near-upright", controllers=("lqr",), runs=3,
                          levels=(0.2,), seed=3, t_final=3.0, chunk=3)
    run_montecarlo(spec, tmp_path)
    df = read_runs(tmp_path)
    assert set(df["loop"]) == {"ideal"} and df["success"].equals(df["settled"].astype(bool))
    assert "balanced" not in df and not any(c.startswith("rig_") for c in df.columns)
    assert summarize(df)[0]["success"] == "settled"


@pytest.mark.slow  # the rig's kernels of two scenarios (in .ci/run)
@pytest.mark.engine_path
def test_tune_on_the_rig_scores_the_montecarlo_draws(tmp_path):
    """``tune --loop rig --robust`` is scored on the draws a Monte Carlo study of the same
    seed runs (mechanical factors and the rig's spread): its balanced count equals the
    study's, scenario by scenario."""
    from underact.analysis.tune import RobustSet, score_rig
    from underact.controllers.presets import preset_design

    design = preset_design("hardware", plant_entry(QUBE))
    robust = RobustSet(spread=0.2, n_plants=4, seed=9)
    score, info = score_rig(design, QUBE, ("near-upright", "tilted"), robust, RigLoop(),
                            dt=1e-4, t_final=1.5)
    total = 0
    for sc in ("near-upright", "tilted"):
        spec = MonteCarloSpec(plant=QUBE, scenario=sc, controllers=("hardware",), runs=4,
                              levels=(0.2,), seed=9, t_final=1.5, loop="rig")
        run_montecarlo(spec, tmp_path / sc)
        total += int(read_runs(tmp_path / sc)["balanced"].sum())
    assert info["balanced"] == total and info["runs"] == 8
    from underact.analysis.stats import wilson_interval

    low = wilson_interval(total, 8)[0]
    assert score >= 100.0 * (1.0 - low)  # ranked first by the Wilson lower bound


@pytest.mark.slow  # a rig kernel on the lane path (in .ci/run)
@pytest.mark.engine_path
def test_a_rig_roa_map_puts_each_start_through_the_rigs_nominal_unit():
    """Each grid point of ``roa --loop rig`` has the outcome of that start run alone in the
    rig's nominal unit with the scenario's perturbation (the same outcomes on every path)."""
    from underact.analysis.roa import GridAxis, roa_map

    xa, ya = GridAxis("phi", 0.1, 0.9, 2), GridAxis("phi_dot", -1.0, 1.0, 2)
    (m,) = roa_map(QUBE, ["lqr"], "near-upright", xa, ya, t_final=1.5, loop=RigLoop())
    assert m.success == "balanced"
    entry = plant_entry(QUBE)
    sc = entry.scenario("near-upright")
    lr = RigLoop(spread=False).runs(entry, entry.params(), [dict(sc.perturbation)], [0],
                                    seed=0, n_total=1, t_final=1.5)
    ctrl = make_controller("lqr", QUBE, entry.params())
    for j, phi in enumerate(xa.values):
        for i, w in enumerate(ya.values):
            one = simulate(lr.plants, ctrl, [0.0, 0.0, phi, w], sensor=lr.sensors,
                           elements=lr.elements, observers=lr.observers, t_final=1.5)
            assert m.settled[i, j] == bool(one["balanced"][0]), (phi, w)
    assert m.settled.any() and not m.settled.all()  # the grid reaches past the rig's region


@pytest.mark.slow  # rig kernels of their own (in .ci/run)
@pytest.mark.engine_path  # the automatic path, which UNDERACT_LANES forces
def test_compare_and_analyze_run_in_the_loop_they_are_given():
    """``compare --loop rig`` runs the nominal unit with the rig's design first and judges it
    ``balanced``; ``analyze --loop rig`` measures the same draws in the rig's loop: from
    0.5 rad LQR diverges on no draw with exact state and unlimited torque (peaks above
    0.5 N m), and under the amplifier it peaks below 0.1 N m and loses draws (the loop is
    applied, not only named)."""
    from underact.analysis.compare import compare_controllers, run_compare
    from underact.analysis.robust_study import robust_study

    assert compare_controllers(QUBE, "rig")[0] == "hardware"
    assert "hardware" not in compare_controllers(QUBE, "ideal")
    runs = run_compare(["near-upright"], [QUBE], ["hardware", "lqr"], t_final=3.0,
                       loop=RigLoop(spread=False))
    recs = [r.record() for r in runs]
    assert [r["loop"] for r in recs] == ["rig", "rig"]
    assert all(r["balanced"] for r in recs) and all(r["balance_residual_phi"] < 0.05
                                                   for r in recs)
    with pytest.raises(ConfigError, match="--u-max"):
        run_compare(["near-upright"], [QUBE], ["lqr"], u_max=1.0, loop=RigLoop())
    kw = {"n_plants": 8, "seed": 3, "t_final": 3.0}
    ideal = robust_study(QUBE, ["lqr"], ["tilted"], **kw).studies[0].outcomes[0]
    rig_study = robust_study(QUBE, ["lqr"], ["tilted"], loop=RigLoop(), **kw)
    rig = rig_study.studies[0].outcomes[0]
    assert ideal.success_name == "settled" and rig.success_name == "balanced"
    assert ideal.n_diverged == 0 and rig.n_diverged > 0
    assert ideal.peak_abs_u_quantile(0.5) > 0.5 > 0.1 > np.nanmax(rig.peak_abs_u)
    assert rig.residual is not None and rig_study.to_dict()["loop"]["name"] == "rig"
    assert "balanced (95 % CI)" in rig_study.describe()


@pytest.mark.slow  # rig kernels of their own (in .ci/run)
@pytest.mark.engine_path
def test_the_rig_early_exit_against_the_trajectory():
    """With the rig's early exit a run that holds the pendulum within the exit band for the
    hold stops there, balanced, its residual the max |phi| of the saved trajectory over that
    hold; the same run without it goes to the horizon, balanced; a run that never enters the
    band (``tuned``'s limit cycle on the rig) is not stopped (scalar path, every step saved)."""
    from underact.observers.rig import BALANCE_WINDOW, EXIT_BAND, EXIT_HOLD

    entry = plant_entry(QUBE)
    rig = RigLoop(spread=False)
    x0 = np.array([0.0, 0.0, 0.2, 0.0])
    out = {}
    for name in ("hardware", "tuned"):
        ctrl = make_controller(name, QUBE, entry.params())
        for exit_ in (True, False):
            lr = rig.runs(entry, entry.params(), [{}], [0], seed=2, n_total=1, t_final=6.0,
                          early_exit=exit_)
            t = simulate(lr.plants, ctrl, x0, sensor=lr.sensors, elements=lr.elements,
                         observers=lr.observers, t_final=6.0, save_every=1, lanes=1)
            out[name, exit_] = (t.run(0), t.to_pandas().iloc[0])
    r, row = out["hardware", True]
    assert row["balanced"] and r.t[-1] < 6.0 and row["balance_exit_s"] == pytest.approx(r.t[-1])
    hold = r.t >= r.t[-1] - EXIT_HOLD + 1e-9
    last = r.t > r.t[-1] - BALANCE_WINDOW + 1e-9  # the residual: the hold's last second
    assert np.abs(r.x[hold, 2]).max() < EXIT_BAND
    assert row["balance_residual_phi"] == pytest.approx(np.abs(r.x[last, 2]).max(), abs=1e-12)
    assert row["balance_residual_phi"] < EXIT_BAND
    full, frow = out["hardware", False]
    assert frow["balanced"] and full.t[-1] == pytest.approx(6.0) and np.isnan(frow["balance_exit_s"])
    for exit_ in (True, False):
        tr, trow = out["tuned", exit_]
        assert not trow["balanced"] and tr.t[-1] == pytest.approx(6.0)


def test_the_early_exit_options_are_checked():
    """The exit band lies within the tolerance, and an exit's hold covers the residual's
    window (only where the exit is on)."""
    Balanced(window=3.0)  # no exit: the hold is not used
    with pytest.raises(ConfigError, match="balance_exit_band.*<= 0.05"):
        Balanced(exit_band=0.2)
    with pytest.raises(ConfigError, match="balance_exit_hold.*>= 3"):
        Balanced(window=3.0, exit_band=0.01)
    assert RigLoop().observers(plant_entry(QUBE), early_exit=True)[-1].exit_band == 0.01
    assert RigLoop().observers(plant_entry(QUBE))[-1].exit_band == 0.0
