"""Frozen results of a simulation, with metrics, saving and plotting."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..normal_forms.rotary_pendulum import to_normal
from ..plants.rotary_pendulum import RotaryPendulumParams

__all__ = ["RunMetrics", "SimulationResult"]


@dataclass(frozen=True, slots=True)
class RunMetrics:
    """Measured outcome of one run (None where a value does not apply)."""

    settled: bool  # |theta|, |phi| < settle_tol from settling_time_s to the end
    settling_time_s: float | None
    peak_abs_u: float  # max |u| over every step (N m)
    control_energy: float  # int u^2 dt (N^2 m^2 s), trapezoid over every step
    final_theta_hat_norm: float | None
    diverged: bool
    divergence_time_s: float | None
    divergence_reason: str | None
    ise_theta: float  # int theta^2 dt
    ise_phi: float  # int phi^2 dt
    residual_theta: float | None  # max |theta| over the residual window (last 2 s)
    residual_phi: float | None
    dt: float
    t_final: float
    t_reached: float  # last simulated time (< t_final after divergence)
    saturated_fraction: float = 0.0  # fraction of the run with u clipped at u_max

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class SimulationResult:
    """Trajectory (decimated) and metrics (from every step) of one run."""

    t: np.ndarray  # (N,)
    x: np.ndarray  # (N, 4) [theta, theta_dot, phi, phi_dot]
    theta_hat: np.ndarray  # (N, M+1) adaptive weights (empty second axis without controller)
    u: np.ndarray  # (N,) control torque (N m)
    metrics: RunMetrics
    config: dict = field(default_factory=dict)
    nominal: RotaryPendulumParams | None = None

    @property
    def z(self) -> np.ndarray:
        """Normal coordinates (eq. 7) of the stored states, with the controller's nominal model."""
        return to_normal(self.x, self.nominal)

    @property
    def theta_hat_norm(self) -> np.ndarray:
        return np.linalg.norm(self.theta_hat, axis=-1)

    def summary(self) -> dict:
        m = self.metrics
        return {
            "settled": m.settled,
            "settling_time_s": m.settling_time_s,
            "peak_abs_u": m.peak_abs_u,
            "control_energy": m.control_energy,
            "final_theta_hat_norm": m.final_theta_hat_norm,
            "diverged": m.diverged,
            "divergence_time_s": m.divergence_time_s,
            "divergence_reason": m.divergence_reason,
            "dt": m.dt,
            "t_final": m.t_final,
        }

    def save(self, directory, name: str = "run") -> tuple[Path, Path]:
        """Write ``NAME.npz`` (trajectory) and ``NAME.json`` (config, version, metrics)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        npz = d / f"{name}.npz"
        np.savez_compressed(npz, t=self.t, x=self.x, theta_hat=self.theta_hat, u=self.u)
        js = d / f"{name}.json"
        js.write_text(json.dumps({"config": self.config, "metrics": self.metrics.to_dict()},
                                 indent=2))
        return npz, js

    def plot(self, axes=None):
        """θ, φ and u against t; returns the matplotlib figure."""
        import matplotlib.pyplot as plt

        if axes is None:
            fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6))
        else:
            fig = axes[0].figure
        axes[0].plot(self.t, self.x[:, 0])
        axes[0].set_ylabel("θ (rad)")
        axes[1].plot(self.t, self.x[:, 2])
        axes[1].set_ylabel("φ (rad)")
        axes[2].plot(self.t, self.u)
        axes[2].set_ylabel("u (N·m)")
        axes[2].set_xlabel("t (s)")
        for ax in axes:
            ax.grid(True, alpha=0.3)
        return fig
