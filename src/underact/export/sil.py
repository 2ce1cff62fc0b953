"""Software in the loop: the exported C controller, in its own process, drives the
library's simulation of the rig through a pipe.

At each sample instant (the exported sample rate) the simulation reads the encoders
(``res * floor(q / res)``, the library's own ``_read``: counts from zero, the pendulum's
upright), writes ``t count_a count_u`` to the controller's stdin and reads ``volts u status``
back; the volts are held over the sample period (one sample late with the loop's
``delay``), and the true plant integrates under the true motor, ``k_u (V - k_e q_a')``, by
the engine's own run loop (:class:`underact.simulation.stepper.ExternalStepper`, RK4 steps of
``dt``). Nothing of the controller runs in Python.

Success is the rig loop's ``balanced``: the run reached its horizon, the pendulum within
``balance_tol`` of upright (on the circle) at every sample of the last second, and the
cart, where the plant has a track, within its limit.
"""

from __future__ import annotations

import math
import subprocess
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..observers.rig import BALANCE_TOL, BALANCE_WINDOW
from ..parts import wrap_angles

__all__ = ["SilRun", "run_sil", "compile_export", "encoder_counts"]


@dataclass(frozen=True)
class SilRun:
    """One software-in-the-loop run: the samples' times, true states, volts, commands and
    statuses, and the outcome."""

    t: np.ndarray
    x: np.ndarray  # (samples, 4): the true state at each sample instant
    volts: np.ndarray
    u: np.ndarray
    status: np.ndarray
    balanced: bool
    diverged: bool
    reason: str | None

    def metrics(self) -> dict:
        """balanced, diverged, the reason, the peak volts."""
        return {"balanced": self.balanced, "diverged": self.diverged,
                "divergence_reason": self.reason,
                "peak_abs_volts": float(np.max(np.abs(self.volts))) if self.volts.size else 0.0}


def compile_export(directory, prefix: str, *, cc: str = "cc", extra=()) -> str:
    """Compile the SIL driver of an export written into ``directory`` (C99, every warning an
    error): the executable's path. A ConfigError with the compiler's message on failure."""
    from pathlib import Path

    d = Path(directory)
    exe = d / f"{prefix}_sil"
    cmd = [cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", *extra, str(d / f"{prefix}.c"),
           str(d / f"{prefix}_sil.c"), "-lm", "-o", str(exe)]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except FileNotFoundError:
        raise ConfigError(f"--cc: no C compiler {cc!r} on this machine") from None
    if r.returncode != 0:
        raise ConfigError(f"export: {' '.join(cmd)} failed:\n{r.stderr}")
    return str(exe)


def run_sil(executable: str, true_plant, motor, x0, *, period: float, resolution: tuple,
            t_final: float, dt: float = 1e-4, delay: int = 0,
            balance_tol: float = BALANCE_TOL, track_limit: float | None = None) -> SilRun:
    """Run the controller process ``executable`` (an export's ``_sil`` driver) against the
    true plant ``true_plant`` (parameters) driven by the true motor ``motor``
    (:class:`~underact.elements.dc_motor.MotorParams`) from ``x0`` for ``t_final`` s."""
    from ..elements.dc_motor import DCMotor
    from ..parts import sample_steps
    from ..registry import plant_for
    from ..simulation.loop import META_STATUS
    from ..simulation.stepper import ExternalStepper

    m = sample_steps(period, dt, "the export's sample period")
    plant = plant_for(true_plant)
    eng = ExternalStepper(plant, [DCMotor(motor, compensate_emf=False)], 1, dt)
    k_u = motor.force_per_volt  # the element converts by its nominal (here the true) motor
    x0 = np.asarray(x0, float)
    if x0.shape != (plant.n_states,) or plant.n_states != 4:
        raise ConfigError(f"x0: give the 4 states [q_a, q_a', q_u, q_u'], got {x0.shape}")
    eng.reset(0, x0, plant.packed())
    n = int(round(t_final / period))
    ts, xs, vs, us, sts = [], [], [], [], []
    held = 0.0
    reason = None
    proc = subprocess.Popen([executable], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, bufsize=1)
    try:
        for j in range(n + 1):
            x = eng.X[0].copy()
            t = j * period
            ts.append(t)
            xs.append(x)
            if j == n:
                break
            v, u, st = _exchange(proc, executable, t, *encoder_counts(x, resolution, j))
            vs.append(v)
            us.append(u)
            sts.append(st)
            if st != 0 and reason is None:
                reason = f"controller status {st} at t = {t:.4g} s"
            out = v if delay == 0 else held
            held = v
            eng.step(np.array([0]), np.array([out * k_u]), np.array([j * m]), m)
            if eng.META[0, META_STATUS] != 0:
                reason = reason or f"the plant's state stopped being finite at t = {t:.4g} s"
                xs.append(eng.X[0].copy())
                ts.append(t + period)
                break
    finally:
        proc.stdin.close()
        proc.wait(timeout=10)
    t_arr, x_arr = np.asarray(ts), np.asarray(xs)
    diverged = eng.META[0, META_STATUS] != 0 or not np.all(np.isfinite(x_arr))
    if track_limit is not None and np.any(np.abs(x_arr[:, 0]) > track_limit):
        reason = reason or "track limit"
        diverged = True
    last = t_arr >= t_arr[-1] - BALANCE_WINDOW + 1e-12  # the rig loop's Balanced window
    wrapped = wrap_angles(x_arr[last, 2])
    reached = t_arr[-1] >= t_final - 1e-9
    balanced = bool(reached and not diverged and np.all(np.abs(wrapped) < balance_tol))
    return SilRun(t_arr, x_arr, np.asarray(vs), np.asarray(us), np.asarray(sts, dtype=int),
                  balanced, bool(diverged or reason is not None), reason)


def _exchange(proc, executable: str, t: float, ca: int, cu: int) -> tuple:
    """One sample through the controller's process: (volts, u, status)."""
    proc.stdin.write(f"{t!r} {ca} {cu}\n")
    proc.stdin.flush()
    line = proc.stdout.readline()
    if not line:
        raise ConfigError(f"sil: the controller process {executable} ended early")
    v, u, st = line.split()
    return float(v), float(u), int(st)


def encoder_counts(x, resolution, j: int) -> tuple:
    """The two encoders' counts of state x = [q_a, q_a', q_u, q_u'] at sample j: the
    library's reading (``underact.sensors.lab._read``, no noise) over each resolution (0 for
    a position that is not finite)."""
    from ..sensors.lab import _read

    out = []
    for q, res in ((x[0], resolution[0]), (x[2], resolution[1])):
        res = float(res)
        out.append(int(round(float(_read(float(q), res, 0.0, 0.0, 0, j, 0)) / res))
                   if math.isfinite(q) else 0)
    return tuple(out)
