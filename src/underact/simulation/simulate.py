"""One entry point for closed-loop simulation: :func:`simulate`."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._version import __version__
from ..errors import ConfigError, NormalFormError
from ..plants.rotary_pendulum import RotaryPendulumParams
from . import kernels as K
from .engine import execute, run_metrics
from .result import SimulationResult

__all__ = ["simulate", "Disturbance"]


@dataclass(frozen=True, slots=True)
class Disturbance:
    """F_d(t) = amplitude * sin(omega * t) on the pendulum (N m), scenario 2 (SPEC.md section 6)."""

    amplitude: float = 0.0  # N m
    omega: float = 2.0  # rad/s

    def __post_init__(self) -> None:
        for f in ("amplitude", "omega"):
            v = getattr(self, f)
            if not math.isfinite(v):
                raise ConfigError(f"disturbance {f}: must be finite, got {v!r}")

    def __call__(self, t):
        return self.amplitude * np.sin(self.omega * np.asarray(t, dtype=float))


def simulate(
    plant: RotaryPendulumParams,
    controller,
    x0,
    *,
    t_final: float = 10.0,
    dt: float = 1e-4,
    disturbance: Disturbance | None = None,
    save_every: int = 10,
    settle_tol: float = 1e-3,
    settle_hold: float = 1.0,
    residual_window: float = 2.0,
    progress: bool = False,
    info: dict | None = None,
) -> SimulationResult:
    """Simulate the rotary pendulum ``plant`` under ``controller`` with fixed-step RK4.

    Parameters
    ----------
    plant : RotaryPendulumParams
        The *true* plant (the controller holds its own nominal parameters).
    controller : FiniteTimeController or None
        None simulates the unforced plant (u = 0).
    x0 : array (4,)
        Initial state [theta, theta_dot, phi, phi_dot].
    t_final, dt : float
        Horizon and step (s); ``t_final/dt`` is rounded to a whole number of steps.
    disturbance : Disturbance, optional
        Torque on the pendulum; none by default.
    save_every : int
        Keep one sample every this many steps (metrics use every step).
    settle_tol, settle_hold : float
        The run is *settled* when |theta| and |phi| stay below ``settle_tol`` (rad)
        from the settling time to the end, and that final stretch lasts at least
        ``settle_hold`` seconds.
    residual_window : float
        Residual max |theta|, |phi| are taken over the last this many seconds.
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    SimulationResult
        Stops at divergence (|phi| reaching pi/2, a non-finite state, Theta_hat
        overflow) and reports its time and reason; no nan is stored.
    """
    if not isinstance(plant, RotaryPendulumParams):
        raise ConfigError(f"plant: expected RotaryPendulumParams, got {type(plant).__name__}")
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.shape != (4,):
        raise ConfigError(f"x0: expected 4 values [theta, theta_dot, phi, phi_dot], got shape "
                          f"{x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise ConfigError(f"x0: must be finite, got {x0.tolist()}")
    if controller is not None and not abs(x0[2]) < K.PHI_LIMIT:
        raise NormalFormError(f"x0: phi = {x0[2]:.6g} rad is outside |phi| < pi/2, where the "
                              f"normal form (eq. 7) and the controller are defined")
    dist = disturbance or Disturbance()
    n_w = 0 if controller is None else controller.n_states
    X0 = np.concatenate([x0, np.zeros(n_w) if controller is None else controller.initial_state()])
    raw = execute([plant], [controller], X0[None, :], fd_amp=dist.amplitude, fd_omega=dist.omega,
                  t_final=t_final, dt=dt, save_every=save_every, settle_tol=settle_tol,
                  residual_window=residual_window, stop_hold=0.0, progress=progress,
                  label=(info or {}).get("label", "simulate"))
    n_saved = int(raw.n_saved[0])
    t = raw.t[0, :n_saved].copy()
    Xs = raw.X[0, :n_saved].copy()
    u = raw.u[0, :n_saved].copy()
    dt = raw.dt
    metrics_obj = run_metrics(raw.metrics[0], Xs[-1, 4:] if n_w else None, float(t[-1]), dt=dt,
                              n_steps=raw.n_steps, settle_hold=settle_hold)
    cfg = {
        "version": __version__,
        "plant": plant.to_dict(),
        "controller": None if controller is None else {
            **controller.to_dict(), "nominal_plant": controller.nominal.to_dict()},
        "x0": x0.tolist(),
        "t_final": float(t_final),
        "dt": dt,
        "disturbance": {"amplitude": dist.amplitude, "omega": dist.omega},
        "save_every": int(save_every),
        "settle_tol": settle_tol,
        "settle_hold": settle_hold,
        "residual_window": residual_window,
    }
    if info:
        cfg.update({k: v for k, v in info.items() if k != "label"})
    nominal = controller.nominal if controller is not None else plant
    return SimulationResult(t=t, x=Xs[:, :4], theta_hat=Xs[:, 4:], u=u, metrics=metrics_obj,
                            config=cfg, nominal=nominal)
