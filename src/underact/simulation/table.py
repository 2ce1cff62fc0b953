"""Results: a table of runs (one row per run), and one run with its trajectory.

A metric a run did not measure is NaN in the table (None in a run's ``metrics`` and in
JSON), never 0: the integrals of a diverged run, the residuals of a run stopped early, the
settling time of a run that did not settle.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Metrics", "SimulationResult", "RunTable"]


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


class Metrics(dict):
    """A run's metrics: a dict with attribute access (``m.settled``); None where not measured."""

    def __getattr__(self, item):
        try:
            return self[item]
        except KeyError:
            raise AttributeError(item) from None

    def __eq__(self, other) -> bool:
        return (isinstance(other, dict) and self.keys() == other.keys()
                and all(_same(self[k], other[k]) for k in self))

    __hash__ = None

    def to_dict(self) -> dict:
        """The metrics as a plain dict."""
        return dict(self)


@dataclass(frozen=True)
class SimulationResult:
    """Trajectory (decimated) and metrics (from every step) of one run."""

    t: np.ndarray  # (N,)
    x: np.ndarray  # (N, n) plant states
    theta_hat: np.ndarray  # (N, m) controller states (the adaptive weights; m may be 0)
    u: np.ndarray  # (N,) input at the plant
    metrics: Metrics
    config: dict = field(default_factory=dict)
    normal_form: object | None = None
    state_names: tuple = ()
    state_units: tuple = ()
    input_unit: str = ""

    @property
    def w(self) -> np.ndarray:
        """The controller's state (alias of ``theta_hat``)."""
        return self.theta_hat

    @property
    def z(self) -> np.ndarray:
        """Normal coordinates (eq. 7) of the stored states, with the controller's nominal model."""
        if self.normal_form is None:
            raise ValueError("z: this run has no controller, hence no normal form")
        return self.normal_form.to_normal(self.x)

    @property
    def z_units(self) -> tuple:
        """The units of z1..z4: the normal form's (``z_units``) given the state's, or the
        state's units where the normal form does not say (z = a map of the same units)."""
        if self.normal_form is not None and hasattr(self.normal_form, "z_units"):
            return tuple(self.normal_form.z_units(self.state_units))
        return tuple(self.state_units)

    @property
    def n_weights(self) -> int:
        """How many of the controller's states are the RBF weights Theta_hat (eq. 55): all
        of them, except for a finite-time design that adapts a (its estimator follows)."""
        c = self.config.get("controller") or {}
        rbf = c.get("rbf") if c.get("kind") == "finite-time" else None
        if not rbf:
            return self.theta_hat.shape[-1]
        centers = rbf.get("centers")
        m = len(centers) if centers else len(rbf["levels"]) ** len(rbf["input_scale"])
        return min(m + 1, self.theta_hat.shape[-1])

    @property
    def theta_hat_norm(self) -> np.ndarray:
        """||Theta_hat||(t) over the RBF weights only."""
        return np.linalg.norm(self.theta_hat[:, :self.n_weights], axis=-1)

    def summary(self) -> dict:
        """The headline metrics: settling, peak |u|, control energy, final |Theta_hat|,
        divergence, dt and t_final (None where not measured)."""
        keys = ("settled", "settling_time_s", "peak_abs_u", "control_energy",
                "final_theta_hat_norm", "diverged", "divergence_time_s", "divergence_reason",
                "dt", "t_final")
        return {k: self.metrics.get(k) for k in keys}

    def save(self, directory, name: str = "run") -> tuple[Path, Path]:
        """Write ``NAME.npz`` (trajectory) and ``NAME.json`` (config, version, metrics)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        npz = d / f"{name}.npz"
        np.savez_compressed(npz, t=self.t, x=self.x, theta_hat=self.theta_hat, u=self.u)
        js = d / f"{name}.json"
        js.write_text(json.dumps({"config": self.config, "metrics": dict(self.metrics)},
                                 indent=2))
        return npz, js

    def plot(self, axes=None):
        """Positions and u against t; returns the matplotlib figure."""
        import matplotlib.pyplot as plt

        names = self.state_names or tuple(f"x{i}" for i in range(self.x.shape[1]))
        idx = list(range(0, self.x.shape[1], 2))
        if axes is None:
            fig, axes = plt.subplots(len(idx) + 1, 1, sharex=True, figsize=(7, 6))
        else:
            fig = axes[0].figure
        for ax, i in zip(axes, idx, strict=False):
            ax.plot(self.t, self.x[:, i])
            unit = self.state_units[i] if self.state_units else ""
            ax.set_ylabel(f"{names[i]} ({unit})" if unit else names[i])
        axes[-1].plot(self.t, self.u)
        axes[-1].set_ylabel(f"u ({self.input_unit})" if self.input_unit else "u")
        axes[-1].set_xlabel("t (s)")
        for ax in axes:
            ax.grid(True, alpha=0.3)
        return fig


def _py(v):
    """A JSON-ready Python value: NaN becomes None, numpy scalars plain Python."""
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return None if math.isnan(v) else v
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


class RunTable:
    """One row per run: its id, seed, full configuration and every metric.

    ``table["settling_time_s"]`` is a column (numpy array, NaN where not measured);
    ``table.row(i)`` a dict; ``table.run(i)`` a :class:`SimulationResult` with the run's
    trajectory when one was kept; ``table.to_pandas()`` a DataFrame.
    """

    def __init__(self, rows: list[dict], configs: list[dict], *, trajectories=None,
                 normal_forms=None, state_names=(), state_units=(), input_unit="",
                 info: dict | None = None):
        self._rows = rows
        self.configs = configs
        self._traj = trajectories  # (t, X, u, n_saved, nx) or None
        self._normal_forms = normal_forms or [None] * len(rows)
        self.state_names = tuple(state_names)
        self.state_units = tuple(state_units)
        self.input_unit = input_unit
        self.info = info or {}

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def columns(self) -> list[str]:
        """The column names (none for an empty table)."""
        return list(self._rows[0]) if self._rows else []

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self.columns:
            raise KeyError(f"{name!r}: not a column; columns: {', '.join(self.columns)}")
        vals = [r[name] for r in self._rows]
        if all(isinstance(v, (bool, np.bool_)) for v in vals):
            return np.array(vals, dtype=bool)
        if all(isinstance(v, (int, float, np.number)) or v is None for v in vals):
            return np.array([np.nan if v is None else v for v in vals], dtype=float)
        return np.array(vals, dtype=object)

    def row(self, i: int) -> dict:
        """Row i as a dict (a copy; NaN where not measured)."""
        return dict(self._rows[i])

    def records(self) -> list[dict]:
        """Rows with their configuration, JSON-ready (NaN as None)."""
        return [{**{k: _py(v) for k, v in r.items()}, "config": c}
                for r, c in zip(self._rows, self.configs, strict=True)]

    def to_pandas(self):
        """A DataFrame: one row per run, metrics and the configuration as JSON text columns."""
        import pandas as pd

        frame = pd.DataFrame(self._rows)
        for key in ("plant", "controller", "elements", "disturbance"):
            frame[f"{key}_config"] = [json.dumps(c.get(key)) for c in self.configs]
        frame["x0"] = [list(c["x0"]) for c in self.configs]
        return frame

    @property
    def has_trajectories(self) -> bool:
        """Whether the table holds the runs' trajectories (what :meth:`run` reads)."""
        return self._traj is not None

    def run(self, i: int) -> SimulationResult:
        """Run i as a :class:`SimulationResult` (its trajectory if kept, else first and last)."""
        t_all, X_all, u_all, n_saved, nx = self._traj
        n = int(n_saved[i])
        X = X_all[i, :n]
        metrics = Metrics({k: (None if isinstance(v, float) and math.isnan(v) else v)
                           for k, v in self._rows[i].items()})
        return SimulationResult(t=t_all[i, :n].copy(), x=X[:, :nx].copy(),
                                theta_hat=X[:, nx:nx + self.configs[i]["n_controller_states"]]
                                .copy(), u=u_all[i, :n].copy(), metrics=metrics,
                                config=self.configs[i], normal_form=self._normal_forms[i],
                                state_names=self.state_names, state_units=self.state_units,
                                input_unit=self.input_unit)
