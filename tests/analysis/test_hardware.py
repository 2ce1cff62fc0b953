"""The realistic loop (encoders, filters, a sampled controller, motor, damping) on our plant
and on MuJoCo: hardware-check."""

import json

import numpy as np
import pytest

from underact.analysis.hardware import hardware_check, realistic_loop
from underact.cli import main

pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def rows():
    return hardware_check("qube-servo-2", ["hardware", "lqr"], ["near-upright"],
                          physics=("underact", "mujoco"), t_final=6.0)


def test_the_hardware_design_and_lqr_hold_the_qube_on_both_physics(rows):
    """At 500 Hz, 2048-count encoders, Quanser's velocity filters and the 10 V amplifier,
    the finite-time `hardware` design and LQR hold the QUBE near upright, on our plant and
    on MuJoCo, with the pendulum within two counts at the end."""
    assert len(rows) == 4
    for r in rows:
        assert r["balanced"] and not r["diverged"], r
        assert r["residual_q_u"] < 2 * 2 * np.pi / 2048 + 1e-12
        assert r["peak_abs_volts"] <= 10.0 + 1e-9


def test_mujoco_and_our_plant_agree_in_the_realistic_loop(rows):
    """The same peak volts (the transient) and control energy on both physics, and LQR's
    RMS torque in the last second. `hardware` holds the pendulum in a limit cycle of about
    one encoder count, whose RMS torque (about 4 % of stall) the two integrators give 26 %
    apart: there both are only asked to be quiet (below a tenth of stall). That limit cycle
    is also a good part of `hardware`'s control energy over these 6 s, and which count a
    sample falls on moves with the last bits of a reading: the two physics' energies were
    10 % apart before the sensor differenced its rounded reading and 15.1 % after (LQR's:
    2 % and 4 %), so `hardware`'s is held to 25 %, LQR's to 15 %."""
    by = {(r["controller"], r["physics"]): r for r in rows}
    stall = 0.05  # N m, the QUBE's motor at 10 V
    for c, energy_tol in (("hardware", 0.25), ("lqr", 0.15)):
        a, b = by[(c, "underact")], by[(c, "mujoco")]
        assert b["peak_abs_volts"] == pytest.approx(a["peak_abs_volts"], rel=0.05)
        assert b["control_energy"] == pytest.approx(a["control_energy"], rel=energy_tol)
    a, b = by[("lqr", "underact")], by[("lqr", "mujoco")]
    assert b["rms_u_last_s"] == pytest.approx(a["rms_u_last_s"], rel=0.25)
    assert max(by[("hardware", ph)]["rms_u_last_s"] for ph in ("underact", "mujoco")) \
        < 0.1 * stall


def test_the_realistic_loop_is_built_from_the_entry():
    loop = realistic_loop("rotpen", rate=1000.0, delay=1)
    assert loop.true_plant.model == "rigid" and loop.true_plant.Dr > 0
    assert loop.sensor.period == pytest.approx(1e-3)
    assert loop.sensor.resolution[0] == pytest.approx(2 * np.pi / 4096)
    assert loop.hold.delay == 1
    assert loop.motor.true.Kg == 70.0


def test_cli_writes_the_runs_as_json(tmp_path, capsys):
    out = tmp_path / "hw.json"
    assert main(["hardware-check", "near-upright", "--controller", "lqr", "--physics",
                 "underact", "--t-final", "3", "--quiet", "--json", str(out)]) == 0
    assert "balanced" in capsys.readouterr().out
    (run,) = json.loads(out.read_text())["runs"]
    for k in ("plant", "physics", "scenario", "controller", "settled", "peak_abs_u",
              "diverged", "peak_abs_volts", "fraction_saturated", "rms_u_last_s"):
        assert k in run
    assert run["physics"] == "underact" and run["plant"] == "qube-servo-2"


@pytest.mark.parametrize("argv,option", [
    (["hardware-check", "--rate", "3000"], "--rate"),
    (["hardware-check", "upside-down"], "upside-down"),
    (["hardware-check", "--noise", "-1"], "--noise"),
])
def test_bad_input(capsys, argv, option):
    try:
        rc = main([*argv, "--quiet"])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2 and option in capsys.readouterr().err


def test_a_plant_without_motor_or_encoders_is_named(capsys):
    """The inertia wheel's parameter set has no motor or encoder data: hardware-check says
    so (not that some preset is missing)."""
    assert main(["hardware-check", "--plant", "inertia-wheel", "--quiet"]) == 2
    assert "names no motor or encoders" in capsys.readouterr().err
