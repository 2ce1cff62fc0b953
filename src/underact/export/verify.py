"""Proof that an exported controller is the library's: two checks.

- :func:`compare_with_engine`: the engine runs the design in the rig loop; its encoder
  readings at every sample are replayed through the compiled C, and each sample's command
  and volts are compared with the library's compiled hooks (the sensor's filter, the normal
  form, the law and the motor's conversion) evaluated on the engine's own controller state
  at that sample. The C integrates its controller state itself, so a difference in its RK4
  or in the law's right-hand side shows in the commands.
- :func:`sil_outcomes`: software in the loop (:mod:`underact.export.sil`) against the
  engine's rig loop, on the nominal rig and on sampled ones (the same draws): whether each
  balances, and how far the two runs' pendulum angles differ.
"""

from __future__ import annotations

import dataclasses
import subprocess

import numpy as np

from ..errors import ConfigError
from .sil import encoder_counts, run_sil

__all__ = ["compare_with_engine", "sil_outcomes", "replay", "dry_run"]


def replay(executable: str, samples) -> np.ndarray:
    """The exported controller's answers to ``samples`` (rows ``t, count_a, count_u``) in one
    process: (n, 3) of volts, u and status."""
    text = "".join(f"{float(t)!r} {int(a)} {int(b)}\n" for t, a, b in samples)
    r = subprocess.run([executable], input=text, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise ConfigError(f"replay: {executable} failed ({r.returncode}): {r.stderr}")
    out = np.array([[float(v) for v in ln.split()] for ln in r.stdout.splitlines() if ln])
    if out.shape != (len(samples), 3):
        raise ConfigError(f"replay: expected {len(samples)} answers, got {out.shape}")
    return out


def dry_run(executable: str, period: float, *, lean: int = 10, hold: float = 0.1) -> dict:
    """What the dry run of docs/deploy.md expects: the volts the controller answers after
    ``hold`` s with the arm at count 0 and the pendulum held still at ``+lean`` and at
    ``-lean`` counts (a fresh controller each)."""
    n = max(1, int(round(hold / period)))
    out = {}
    for c in (lean, -lean):
        ans = replay(executable, [(j * period, 0, c) for j in range(n)])
        out[c] = float(ans[-1, 0])
    return out


def _engine_run(export, x0, t_final: float):
    """The engine's rig-loop run of the export's design on the nominal rig, saved at every
    sample instant."""
    from ..analysis.hardware import realistic_loop
    from ..simulation.simulate import simulate

    parts = export.parts
    rl = realistic_loop(parts.plant, rate=1.0 / parts.period, dt=parts.dt)
    return simulate([rl.true_plant], parts.controller, x0, sensor=rl.sensor,
                    elements=rl.elements, t_final=t_final, dt=parts.dt,
                    save_every=parts.substeps).run(0)


def compare_with_engine(export, executable: str, x0, *, t_final: float = 10.0) -> dict:
    """The C against the library on the engine's recorded readings (module docstring):
    the largest difference of the command u over the run relative to the run's largest
    |u|, and of the volts relative to the largest command in volts before the amplifier's
    clip; the samples compared (up to where the engine's run ends: a run that fails is
    compared until it fails)."""
    from ..elements.dc_motor import DCMotor, _volts
    from ..sensors.lab import _update

    parts = export.parts
    r = _engine_run(export, x0, t_final)
    res = parts.resolution
    # the samples the engine's controller took: every saved state at a sample instant (a run
    # that stops keeps its last good state too, at a step that may fall between samples)
    k = np.rint(r.t / parts.period)
    n = int(np.sum((np.abs(r.t - k * parts.period) < 1e-9) & (k == np.arange(len(r.t)))))
    if not r.metrics.get("diverged"):
        n -= 1  # the last sample is the horizon, where no command is taken
    if n < 1:
        raise ConfigError("compare: the engine's run took no sample")
    samples = [(float(r.t[j]), *encoder_counts(r.x[j], res, j)) for j in range(n)]
    c_out = replay(executable, samples)
    law = type(parts.controller).hooks.functions["law"]
    to_normal = type(parts.normal_form).hooks.functions["to_normal"]
    d, z = np.zeros(7), np.zeros(4)
    dw = np.zeros(max(1, parts.w0.size))
    scratch = np.zeros(max(1, parts.n_scratch))
    lib = np.zeros((n, 3))  # u, volts, volts before the clip
    m = parts.motor
    unclipped = DCMotor(dataclasses.replace(m.true, v_max=1e300), nominal=m.nominal,
                        compensate_emf=m.compensate_emf,
                        velocity_index=m.velocity_index).packed(dt=parts.dt)
    for j, (t, ca, cu) in enumerate(samples):
        _update(d, parts.p_sensor, res[0] * ca, res[1] * cu, 0.0, 0.0)
        y = d[:4].copy()
        to_normal(y, parts.p_nf, z)
        u = law(t, y, z, np.array(r.w[j], float), parts.p_ctrl, dw[:parts.w0.size], scratch)
        v, _ = _volts(u, y[1], parts.p_motor)
        lib[j] = u, v, _volts(u, y[1], unclipped)[0]
    du = np.max(np.abs(c_out[:, 1] - lib[:, 0])) / max(np.max(np.abs(lib[:, 0])), 1e-300)
    # the volts relative to the largest command in volts before the clip: where the
    # amplifier clips, the volts' own scale is the limit while the command's error is u's
    dv = np.max(np.abs(c_out[:, 0] - lib[:, 1])) / max(np.max(np.abs(lib[:, 2])), 1e-300)
    return {"samples": n, "engine_diverged": bool(r.metrics.get("diverged")),
            "max_rel_u": float(du), "max_rel_volts": float(dv),
            "statuses": sorted({int(s) for s in c_out[:, 2]}),
            "peak_abs_u": float(np.max(np.abs(lib[:, 0]))),
            "peak_abs_volts": float(np.max(np.abs(lib[:, 1])))}


def sil_outcomes(export, executable: str, x0, *, n_sampled: int = 0, seed: int = 0,
                 spread: float = 0.2, t_final: float = 10.0) -> list[dict]:
    """Software in the loop against the engine's rig loop from ``x0``: the nominal rig, then
    ``n_sampled`` rigs drawn as a rig study draws them (every mechanical parameter times a
    factor in [1 - spread, 1 + spread], then the rig's spread; seed ``seed``). One dict per
    rig: both outcomes, both peak volts and the largest difference of the pendulum angle
    at the sample instants."""
    from ..loops import RigLoop
    from ..registry import plant_entry, plant_for, random_factors
    from ..simulation.simulate import simulate

    parts = export.parts
    entry = plant_entry(parts.plant)
    loop = RigLoop(rate=1.0 / parts.period, spread=True)
    rows = []
    nominal_loop = RigLoop(rate=1.0 / parts.period, spread=False)
    runs = [("nominal", nominal_loop.runs(entry, entry.params(), [{}], [0], seed=seed,
                                          n_total=1, t_final=t_final, dt=parts.dt))]
    if n_sampled:
        fields = tuple(plant_for(loop.true_nominal(entry)).uncertain_fields)
        factors = random_factors(fields, n_sampled, spread=spread, seed=seed)
        runs.append(("sampled", loop.runs(entry, entry.params(), factors, range(n_sampled),
                                          seed=seed, n_total=n_sampled, t_final=t_final,
                                          dt=parts.dt)))
    for label, lr in runs:
        tab = simulate(lr.plants, parts.controller, x0, sensor=lr.sensors, elements=lr.elements,
                       observers=lr.observers, t_final=t_final, dt=parts.dt,
                       save_every=parts.substeps, lanes=1)
        for i, plant in enumerate(lr.plants):
            motor = lr.elements[i][-1].true
            s = run_sil(executable, plant, motor, x0, period=parts.period,
                        resolution=parts.resolution, t_final=t_final, dt=parts.dt,
                        balance_tol=loop.balance_tol, track_limit=entry.track_limit)
            er = tab.run(i)
            m = er.metrics
            k = min(len(er.t), len(s.t))
            rows.append({"rig": label if label == "nominal" else f"{label} {i}",
                         "engine_balanced": bool(m["balanced"]), "sil_balanced": s.balanced,
                         "engine_diverged": bool(m["diverged"]), "sil_diverged": s.diverged,
                         "sil_reason": s.reason,
                         "max_abs_dq_u": float(np.max(np.abs(er.x[:k, 2] - s.x[:k, 2]))),
                         "engine_peak_volts": float(np.max(np.abs(
                             lr.elements[i][-1].volts(er.u, er.x[:, 1])))),
                         "sil_peak_volts": s.metrics()["peak_abs_volts"],
                         "draw": lr.draws[i]})
    return rows
