"""What a lab rig does to a controller: the realistic loop, on our plant and on MuJoCo.

The realistic loop of a plant entry that names its motor and encoders:

- the true plant is the rigid-body model (``model="rigid"`` where the plant has one) with
  viscous damping on, from the entry's own parameters; the controller is built, as always,
  on the nominal plant;
- sensors (:class:`~underact.sensors.lab.LabSensors`): encoders of the entry's resolution
  sampled at f_s, velocities by A s/(s + A) with Quanser's A = 50 1/s (arm) and 100 1/s
  (pendulum) by Tustin, optional Gaussian noise;
- the controller's output held at f_s (:class:`~underact.elements.zero_order_hold.ZeroOrderHold`,
  optionally one sample late), then the DC motor and its amplifier
  (:class:`~underact.elements.dc_motor.DCMotor`, ``+-v_max``).

A run is reported by ``balanced``: it did not diverge and the pendulum stayed within
``balance_tol`` (0.05 rad, about 3 degrees) of upright over the last second. The strict
``settled`` of the other studies (every position within 1e-3) cannot hold under encoders
whose count is 3e-3 rad (QUBE), so both are given. Also measured: the peak amplifier
voltage, the fraction of the run the amplifier clipped, and the chattering of u at rest
(the RMS of the plant's input over the last second).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..controllers.files import make_controller
from ..elements.dc_motor import DCMotor
from ..elements.swing_up import scenario_elements
from ..errors import ConfigError
from ..loops import RigLoop
from ..observers.rig import BALANCE_TOL, Balanced
from ..observers.standard import default_observers
from ..registry import plant_entry
from ..simulation.simulate import simulate

__all__ = ["RealisticLoop", "realistic_loop", "hardware_check", "PHYSICS", "BALANCE_TOL"]

PHYSICS = ("underact", "mujoco")


@dataclasses.dataclass(frozen=True)
class RealisticLoop:
    """The parts of a realistic loop for one plant entry (see the module docstring)."""

    true_plant: object  # parameters
    sensor: object  # underact.sensors.lab.LabSensors
    hold: object  # underact.elements.zero_order_hold.ZeroOrderHold
    motor: DCMotor

    @property
    def elements(self) -> tuple:
        """The elements after the controller: the hold, then the motor."""
        return (self.hold, self.motor)


def realistic_loop(plant: str, *, rate: float = 500.0, delay: int = 0,
                   noise_std: tuple = (0.0, 0.0), velocity_bandwidth=(50.0, 100.0),
                   seed: int = 0, dt: float = 1e-4) -> RealisticLoop:
    """The realistic loop of plant entry ``plant`` at sample rate ``rate`` (Hz): the rig
    loop's parts (:class:`underact.loops.RigLoop`) for its nominal unit, without the spread."""
    entry = plant_entry(plant)
    rig = RigLoop(rate=rate, delay=delay, noise_std=tuple(noise_std),
                  velocity_bandwidth=tuple(velocity_bandwidth), spread=False)
    rig.check_entry(entry)
    return RealisticLoop(rig.true_nominal(entry), rig.sensor(entry, dt, int(seed)),
                         rig.hold(dt), DCMotor(entry.motor))


def _summarize(t, x, u, diverged, reason, t_div, loop: RealisticLoop, horizon: float,
               metrics: dict) -> dict:
    """A run's row: ``balanced`` and the residuals are the Balanced observer's (the pendulum
    judged on the circle after a swing-up's catch), the volts and the last second's rms u
    from the saved trajectory."""
    last = t >= t[-1] - 1.0 + 1e-12
    volts = loop.motor.volts(u, x[:, 1])
    # the observer's residual columns, one per position in order: the actuated, the pendulum
    res_a, res_u = (v for k, v in metrics.items() if k.startswith("balance_residual_"))
    tail_ok = (not diverged) and t[-1] >= horizon - 1e-9
    return {**{k: metrics.get(k) for k in ("settled", "settling_time_s", "peak_abs_u",
                                           "control_energy")},
            "diverged": bool(diverged), "divergence_reason": reason,
            "divergence_time_s": float(t_div) if diverged else None,
            "balanced": bool(metrics["balanced"]),
            "peak_abs_volts": float(np.abs(volts).max()),
            "rms_u_last_s": float(np.sqrt(np.mean(u[last] ** 2))) if tail_ok else None,
            "residual_q_a": res_a if tail_ok else None,
            "residual_q_u": res_u if tail_ok else None}


def hardware_check(plant: str, controllers, scenarios=("near-upright", "paper-1"), *,
                   physics=("underact",), rate: float = 500.0, delay: int = 0,
                   noise_std=(0.0, 0.0), t_final: float = 10.0, dt: float = 1e-4,
                   seed: int = 0, progress=None) -> list[dict]:
    """Every controller from every scenario's start under the realistic loop, on each
    physics; one dict per run (the keys of ``summary.json``'s runs, ``plant``, ``physics``,
    ``balanced``, ``peak_abs_volts``, ``fraction_saturated``, ``rms_u_last_s``)."""
    for ph in physics:
        if ph not in PHYSICS:
            raise ConfigError(f"--physics: must be one of {', '.join(PHYSICS)}, got {ph!r}")
    entry = plant_entry(plant)
    for sc in scenarios:
        entry.scenario(sc)
    nominal = entry.params()
    loop = realistic_loop(plant, rate=rate, delay=delay, noise_std=noise_std, seed=seed, dt=dt)
    ctrls = [make_controller(c, plant, nominal) for c in controllers]
    save = max(1, round(loop.sensor.period / dt))
    observers = default_observers() + (Balanced(tol=BALANCE_TOL),)
    rows = []
    for sc_name in scenarios:
        sc = entry.scenario(sc_name)
        x0 = np.asarray(sc.x0, float)
        # the swing-up and catch, where the scenario has one, ahead of the hold and the motor
        elements = scenario_elements(sc, entry, nominal) + loop.elements
        for name, ctrl in zip(controllers, ctrls, strict=True):
            for ph in physics:
                # the same controller, sensor, elements and compiled observers on both
                if ph == "underact":
                    r = simulate([loop.true_plant], ctrl, x0, sensor=loop.sensor,
                                 elements=elements, observers=observers, t_final=t_final,
                                 dt=dt, save_every=save).run(0)
                else:
                    from ..physics.mujoco import simulate_mujoco

                    r = simulate_mujoco(loop.true_plant, x0, t_final=t_final, dt=dt,
                                        controller=ctrl, sensor=loop.sensor,
                                        elements=elements, observers=observers,
                                        save_every=save)
                m = r.metrics
                row = _summarize(r.t, r.x, r.u, bool(m["diverged"]), m.get("divergence_reason"),
                                 m.get("divergence_time_s"), loop, t_final, m)
                row["fraction_saturated"] = m.get("saturated_fraction")
                if sc.swing_up:  # when the controller took over, and how often it switched
                    row["catch_time_s"] = m.get("catch_time_s")
                    row["switches"] = m.get("switches")
                rows.append({"plant": plant, "physics": ph, "scenario": sc_name,
                             "controller": name, **row})
                if progress:
                    progress.advance(1, f"{sc_name}, {name}, {ph}")
    return rows
