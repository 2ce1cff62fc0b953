"""The robustness suite: criteria as entries, paired draws, scores, and the pulse part."""

import json
import math

import numpy as np
import pandas as pd
import pytest

import underact as ua
from underact.analysis import robustness_suite as rs
from underact.analysis.stats import wilson_interval
from underact.cli import main
from underact.disturbances.pulses import GaussianPulses, _force
from underact.errors import ConfigError


def test_pulses_compiled_force_is_the_gaussian_sum():
    d = GaussianPulses(((0.3, 1.0, 0.05), (-0.2, 1.2, 0.1)))
    p = d.packed()
    t = np.linspace(0.0, 2.5, 501)
    by_hand = (0.3 * np.exp(-(t - 1.0) ** 2 / (2 * 0.05**2))
               - 0.2 * np.exp(-(t - 1.2) ** 2 / (2 * 0.1**2)))
    compiled = np.array([_force(ti, p) for ti in t])
    np.testing.assert_allclose(compiled, by_hand, rtol=0, atol=1e-13)
    np.testing.assert_allclose(d(t), by_hand, rtol=0, atol=1e-15)
    # the impulse of one pulse: a s sqrt(2 pi)
    tt = np.linspace(0.0, 2.0, 40001)
    one = GaussianPulses(((0.3, 1.0, 0.05),))
    imp = np.trapezoid([_force(ti, one.packed()) for ti in tt], tt)
    assert imp == pytest.approx(0.3 * 0.05 * math.sqrt(2 * math.pi), rel=1e-9)
    assert GaussianPulses.from_dict(json.loads(json.dumps(d.to_dict()))) == d
    with pytest.raises(ConfigError, match=r"pulses\[1\]\.width_s"):
        GaussianPulses(((0.1, 1.0, 0.05), (0.1, 1.0, 0.0)))
    with pytest.raises(ConfigError, match=r"pulses\[0\]"):
        GaussianPulses(((0.1, 1.0),))


def test_a_pulse_pushes_the_pendulum_by_its_impulse():
    """Unforced pendulum at rest upright (an equilibrium): a short pulse leaves the momentum
    conjugate to phi equal to the impulse (gravity's torque over so short a time adds about
    0.4 % of it)."""
    nom = ua.plant_params("qube-servo-2")
    a, c, s = 1e-3, 0.006, 0.001
    t = ua.simulate([nom], None, np.zeros(4), disturbance=[GaussianPulses(((a, c, s),))],
                    t_final=0.012, dt=1e-6).run(0)
    x = t.x[-1]
    from underact.registry import plant_for

    mom = plant_for(nom).mass_matrix(x) @ x[[1, 3]]
    assert mom[1] == pytest.approx(a * s * math.sqrt(2 * math.pi), rel=1e-2)
    assert abs(mom[0]) < 1e-3 * abs(mom[1])


@pytest.fixture(scope="module")
def small():
    # the original criteria; the DFKI ones in their own (slow) test below
    return rs.run_suite("qube-servo-2", ["tuned", "backstepping"], n_levels=3, repetitions=2,
                        t_final=6.0, seed=4, criteria=ORIGINAL)


ORIGINAL = ["parameters", "initial-angle", "pulses", "noise", "delay", "actuator"]


def test_suite_runs_every_criterion_on_paired_setups(small):
    df = small.runs
    nom = ua.plant_params("qube-servo-2")
    names = [c.name for c in small.criteria]
    assert names == [f"param:{f}" for f in ("m", "l", "J", "L", "I")] + [
        "initial-angle", "pulses", "noise", "delay", "actuator"]
    assert list(rs.criterion_names())[:9] == ORIGINAL + [
        "velocity-noise", "torque-noise", "torque-response"]  # every group runs by default
    counts = df.groupby(["criterion", "controller"]).size()
    assert counts[("pulses", "tuned")] == 6 and counts[("param:m", "tuned")] == 3
    # one parameter moves, every other stays nominal
    row = df[(df.criterion == "param:L") & (df.level_index == 0)].iloc[0]
    plant = json.loads(row["run_config"])["plant"]
    assert plant["L"] == pytest.approx(0.75 * nom.L, rel=1e-15)
    assert plant["m"] == nom.m and plant["l"] == nom.l
    # the initial-angle criterion sets phi(0), everything else at rest
    ia = df[(df.criterion == "initial-angle")]
    assert [x[2] for x in ia["x0"]][:3] == pytest.approx([0.0, 0.45 * math.pi / 2,
                                                          0.9 * math.pi / 2])
    # both controllers saw the same pulses
    dist = df[df.criterion == "pulses"].groupby("controller")["run_config"].apply(
        lambda v: [json.loads(c)["disturbance"] for c in v])
    assert dist["tuned"] == dist["backstepping"]
    peaks = [max(abs(p[0]) for p in d["pulses"]) for d in dist["tuned"]]
    scale = nom.disturbance_scale
    assert peaks == pytest.approx([0, 0, 1.5 * scale, 1.5 * scale, 3 * scale, 3 * scale])


def test_scores_are_the_settled_fractions(small):
    sc = small.scores()
    df = small.runs
    for r in sc:
        if r["criterion"] == "overall":
            mine = [q["score"] for q in sc if q["controller"] == r["controller"]
                    and q["criterion"] != "overall"]
            assert r["score"] == pytest.approx(np.mean(mine))
            continue
        g = df[(df.criterion == r["criterion"]) & (df.controller == r["controller"])]
        assert r["score"] == g["success"].mean()
        assert g["success"].equals(g["settled" if r["success"] == "settled" else "balanced"])
        assert (r["wilson_low"], r["wilson_high"]) == pytest.approx(
            wilson_interval(int(g["success"].sum()), len(g)))
    # noise, delay and the actuator's lag are judged by the final state, the rest by settling
    crit = {r["criterion"]: r["success"] for r in sc if r["controller"] == "tuned"}
    assert {c for c, v in crit.items() if v == "balanced"} == {"noise", "delay", "actuator"}
    # the large-angle starts separate them: backstepping leaves the domain from 81 degrees
    ia = {r["controller"]: r["score"] for r in sc if r["criterion"] == "initial-angle"}
    assert ia["tuned"] > ia["backstepping"]


@pytest.mark.slow  # three more kernels (in .ci/run)
@pytest.mark.engine_path
def test_the_dfki_criteria_move_what_they_name():
    """velocity-noise on the estimates, torque-noise and torque-response as elements, at the
    benchmark's levels, each judged balanced."""
    r = rs.run_suite("qube-servo-2", ["tuned"], n_levels=3, repetitions=2, t_final=4.0,
                     seed=4, criteria=["velocity-noise", "torque-noise", "torque-response"])
    df = r.runs
    assert {s["success"] for s in r.scores() if s["criterion"] != "overall"} == {"balanced"}
    cfg = {c: [json.loads(x) for x in df[df.criterion == c]["run_config"]]
           for c in ("velocity-noise", "torque-noise", "torque-response")}
    assert [c["sensor"]["velocity_noise_std"][1] for c in cfg["velocity-noise"]] == \
        pytest.approx([0, 0, 0.25, 0.25, 0.5, 0.5])
    nom = ua.plant_params("qube-servo-2")
    assert [e["kind"] for c in cfg["torque-noise"] for e in c["elements"]] == \
        ["torque-noise"] * 6
    assert [c["elements"][0]["std"] for c in cfg["torque-noise"]] == pytest.approx(
        [0, 0, 0.5 * nom.mgl, 0.5 * nom.mgl, nom.mgl, nom.mgl])
    assert [c["elements"][0]["k"] for c in cfg["torque-response"]] == pytest.approx(
        [0.1, 1.05, 2.0])


def test_same_seed_same_runs_other_seed_other_pulses(small):
    again = rs.run_suite("qube-servo-2", ["tuned"], criteria=["pulses"], n_levels=3,
                         repetitions=2, t_final=6.0, seed=4)
    mine = small.runs[(small.runs.criterion == "pulses") & (small.runs.controller == "tuned")]
    pd.testing.assert_series_equal(mine["run_config"].reset_index(drop=True),
                                   again.runs["run_config"].reset_index(drop=True))
    other = rs.run_suite("qube-servo-2", ["tuned"], criteria=["pulses"], n_levels=3,
                         repetitions=2, t_final=6.0, seed=5)
    assert list(other.runs["run_config"]) != list(again.runs["run_config"])


def test_a_criterion_is_one_entry():
    """A criterion of one's own: a registered factory; it runs beside the others."""
    def heavier_arm(ctx):
        def setup(level, rng):
            return rs.RunSetup(plant=ctx.nominal.perturbed(I=level), x0=ctx.x0)
        return rs.Criterion("heavy-arm", "arm inertia up to 3x", "factor on I", (1.0, 3.0), 1,
                            setup)

    rs.register_criterion("heavy-arm", heavier_arm)
    try:
        r = rs.run_suite("qube-servo-2", ["lqr"], criteria=["heavy-arm"], n_levels=2,
                         t_final=4.0)
        assert list(r.runs["criterion"]) == ["heavy-arm"] * 2
        with pytest.raises(ConfigError, match="registered already"):
            rs.register_criterion("heavy-arm", heavier_arm)
    finally:
        del rs.CRITERIA["heavy-arm"]


def test_cli_writes_table_and_figures(tmp_path, capsys):
    out = tmp_path / "rb"
    assert main(["robustness", "--controller", "lqr", "--criteria", "initial-angle", "pulses",
                 "--levels", "2", "--repetitions", "1", "--t-final", "5", "--quiet", "--out",
                 str(out)]) == 0
    text = capsys.readouterr().out
    assert "overall" in text and "success: parameters, damping, initial angle, pulses: settled" in text
    sc = pd.read_csv(out / "scores.csv")
    assert set(sc["criterion"]) == {"initial-angle", "pulses", "overall"}
    assert len(pd.read_parquet(out / "runs.parquet")) == 4
    assert (out / "robustness.png").stat().st_size > 10_000
    assert (out / "robustness_levels.png").stat().st_size > 10_000


@pytest.mark.parametrize("argv,option", [
    (["robustness", "--criteria", "wind"], "--criteria"),
    (["robustness", "--levels", "1"], "--levels"),
    (["robustness", "--t-final", "1.5"], "t-final"),
    (["robustness", "--scenario", "upside-down"], "upside-down"),
    (["robustness", "--plant", "cart-pole", "--swing-up"], "swing-up: cart-pole"),
])
def test_bad_input(tmp_path, capsys, argv, option):
    out = tmp_path / "rb"
    try:
        rc = main([*argv, "--quiet", "--out", str(out)])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2 and option in capsys.readouterr().err
    assert not out.exists()


def test_the_ideal_loop_runs_the_balancing_law_alone(small):
    """No swing-up in the ideal loop unless asked; asking on a plant without one, or with
    a value that is not a bool, is a ConfigError naming the option."""
    assert small.config["swing_up"] is False
    assert "balancing law alone" in small.config["base"]
    assert not any(json.loads(c)["elements"] for c in
                   small.runs[small.runs.criterion == "pulses"]["run_config"])
    with pytest.raises(ConfigError, match="swing-up: cart-pole has no swing-up"):
        rs.run_suite("cart-pole", ["lqr"], criteria=["pulses"], n_levels=2, swing_up=True)
    with pytest.raises(ConfigError, match="swing-up: expected"):
        rs.run_suite("qube-servo-2", ["lqr"], criteria=["pulses"], n_levels=2, swing_up=1)


def test_sensor_and_actuator_criteria_degrade_with_their_level(small):
    """Noise, a one-sample delay and a lagging actuator: the loop fails at their largest
    levels and holds at their smallest, and the runs carry the sensor and elements."""
    df = small.runs
    for crit in ("noise", "delay", "actuator"):
        g = df[(df.criterion == crit) & (df.controller == "tuned")]
        lo, hi = g.level.min(), g.level.max()
        assert g[g.level == lo].settled.all(), crit
        assert not g[g.level == hi].settled.any(), crit
    cfg = json.loads(df[(df.criterion == "noise") & (df.level_index == 2)].iloc[0]["run_config"])
    assert cfg["sensor"]["kind"] == "lab-sensors" and cfg["sensor"]["noise_std"][0] == 0.01
    cfg = json.loads(df[(df.criterion == "delay") & (df.level_index == 2)].iloc[0]["run_config"])
    assert cfg["elements"] == [{"kind": "zero-order-hold", "period": pytest.approx(0.02),
                                "delay": 1}]
    cfg = json.loads(df[df.criterion == "actuator"].iloc[0]["run_config"])
    assert cfg["elements"][0]["kind"] == "first-order-lag"


@pytest.mark.slow  # rig kernels on this machine's path (in .ci/run)
@pytest.mark.engine_path
def test_the_suite_on_the_rig_moves_the_rigs_own_parts():
    """``robustness --loop rig``: the noise criterion on the encoders' readings, the delay
    criterion on the whole loop's sample period, every run judged balanced, on the rig's
    nominal unit."""
    from underact.loops import RigLoop
    from underact.registry import plant_entry

    r = rs.run_suite("qube-servo-2", ["lqr"], criteria=["noise", "delay", "parameters",
                                                       "damping"],
                     n_levels=2, repetitions=1, t_final=2.0, loop=RigLoop())
    df = r.runs
    assert df["success"].equals(df["balanced"].astype(bool))
    cfg = {c: [json.loads(x) for x in df[df.criterion == c]["run_config"]]
           for c in ("noise", "delay", "param:I", "damping:Dr")}
    assert [c["sensor"]["noise_std"] for c in cfg["noise"]] == [[0.0, 0.0], [0.01, 0.01]]
    assert [c["sensor"]["period"] for c in cfg["delay"]] == pytest.approx([0.002, 0.02])
    # the QUBE has a swing-up: on the rig every run has it by default, ahead of the hold
    assert r.config["swing_up"] and all(c["elements"][0]["kind"] == "swing-up-catch"
                                        for v in cfg.values() for c in v)
    holds = [c["elements"][1] for c in cfg["delay"]]
    assert [h["kind"] for h in holds] == ["zero-order-hold"] * 2
    assert [h["delay"] for h in holds] == [1, 1]
    assert [h["period"] for h in holds] == pytest.approx([0.002, 0.02])
    assert all(c["elements"][-1]["kind"] == "dc-motor" for v in cfg.values() for c in v)
    rigid = plant_entry("qube-servo-2").params(damping=True, model="rigid")
    assert [c["plant"]["I"] for c in cfg["param:I"]] == pytest.approx([0.75 * rigid.I,
                                                                       1.25 * rigid.I])
    assert all(c["plant"]["model"] == "rigid" for c in cfg["param:I"])
    # the damping criterion moves the rig unit's arm damping, the pendulum's stays its own
    assert [c["plant"]["Dr"] for c in cfg["damping:Dr"]] == pytest.approx([0.0, 3e-3])
    assert all(c["plant"]["Dp"] == rigid.Dp and c["plant"]["model"] == "rigid"
               for c in cfg["damping:Dr"])
    assert {s["success"] for s in r.scores() if s["criterion"] != "overall"} == {"balanced"}


@pytest.mark.slow  # rig kernels, 15 s runs (in .ci/run)
@pytest.mark.engine_path  # this machine's path
def test_under_the_swing_up_a_knocked_over_pendulum_is_balanced_again():
    """Pulses of 2.1 m g l on the QUBE's rig knock every balancing law over (above 1.35 m g l
    none recovers under the amplifier's limit); under the swing-up and catch the same runs
    end balanced, and the rows say which was run."""
    from underact.loops import RigLoop

    kw = dict(criteria=["pulses"], n_levels=2, repetitions=2, pulse_max=2.1, seed=3,
              loop=RigLoop())
    up = rs.run_suite("qube-servo-2", ["hardware"], **kw)
    alone = rs.run_suite("qube-servo-2", ["hardware"], swing_up=False, **kw)
    for r in (up, alone):
        assert r.runs[r.runs.level == 0.0]["success"].all()
    hit = [r.runs[r.runs.level > 0] for r in (up, alone)]
    assert hit[0]["success"].all() and not hit[1]["success"].any()
    assert (hit[0]["switches"] >= 2).all()  # lost and caught again
    assert up.config["swing_up"] and not alone.config["swing_up"]
    assert [json.loads(c)["disturbance"] for c in hit[0]["run_config"]] == [
        json.loads(c)["disturbance"] for c in hit[1]["run_config"]]


def test_the_damping_criteria_move_one_damping_from_zero_to_twice_the_sources():
    """``damping:<field>``: each viscous damping the entry's damping option sets, alone, from
    0 to twice the most a source gives (QUBE: Quanser's arm 1.5e-3 and gym_brt's pendulum
    5e-5 N m s/rad; ROTPEN and the cart-pole's pole: 0.0024 within a factor 2; the IP02
    cart: 5.4 N s/m), none for the inertia wheel, whose damping no source gives."""
    assert rs.damping_ranges("qube-servo-2") == pytest.approx({"Dr": 3e-3, "Dp": 1e-4})
    assert rs.damping_ranges("rotpen") == pytest.approx({"Dr": 4 * 0.0024, "Dp": 4 * 0.0024})
    assert rs.damping_ranges("cart-pole") == pytest.approx({"B_eq": 10.8, "B_p": 4 * 0.0024})
    assert rs.damping_ranges("inertia-wheel") == {}
    r = rs.run_suite("qube-servo-2", ["lqr"], criteria=["damping"], n_levels=3,
                     t_final=2.0)
    df = r.runs
    assert [c.name for c in r.criteria] == ["damping:Dr", "damping:Dp"]
    nom = ua.plant_params("qube-servo-2")
    tops = {"Dr": 3e-3, "Dp": 1e-4}
    for f, other in (("Dr", "Dp"), ("Dp", "Dr")):
        plants = [json.loads(c)["plant"] for c in df[df.criterion == f"damping:{f}"]["run_config"]]
        assert [p[f] for p in plants] == pytest.approx([0.0, tops[f] / 2, tops[f]])
        assert all(p[other] == 0.0 and p["m"] == nom.m and p["I"] == nom.I for p in plants)
    assert (df["success"] == df["settled"].astype(bool)).all()
