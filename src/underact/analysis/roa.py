"""Region of attraction maps: a grid over two initial coordinates, each run to settle or diverge.

Every grid point starts from the scenario's initial state with two coordinates replaced,
on the scenario's (true) plant with its disturbance; the run stops early once settled or
diverged. A point counts as in the region when the run settled within the horizon. The
settled-area fraction is the fraction of grid points that settled (points outside the
normal form's domain, |q_u| >= pi/2, count as not settled and are marked).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..controllers.files import make_controller
from ..disturbances.sine import SineDisturbance
from ..errors import ConfigError
from ..registry import plant_entry, plant_for
from ..simulation.simulate import simulate

__all__ = ["GridAxis", "parse_axis", "RoaMap", "roa_map", "plot_roa"]


@dataclass(frozen=True)
class GridAxis:
    """One axis of the grid: a state coordinate by name and its n values from lo to hi."""

    name: str
    lo: float
    hi: float
    n: int

    @property
    def values(self) -> np.ndarray:
        """The n grid values, lo to hi inclusive."""
        return np.linspace(self.lo, self.hi, self.n)


def parse_axis(text: str) -> GridAxis:
    """``NAME:LO:HI:N`` (e.g. ``phi:-1.4:1.4:41``) as a GridAxis, or a ConfigError."""
    parts = text.split(":")
    if len(parts) != 4:
        raise ConfigError(f"--grid: expected NAME:LO:HI:N, got {text!r}")
    name, lo, hi, n = parts
    try:
        lo_f, hi_f, n_i = float(lo), float(hi), int(n)
    except ValueError:
        raise ConfigError(f"--grid: LO and HI must be numbers and N an integer, got "
                          f"{text!r}") from None
    if not (math.isfinite(lo_f) and math.isfinite(hi_f) and lo_f < hi_f):
        raise ConfigError(f"--grid: need finite LO < HI, got {text!r}")
    if n_i < 2:
        raise ConfigError(f"--grid: need N >= 2 points, got {text!r}")
    return GridAxis(name, lo_f, hi_f, n_i)


@dataclass(frozen=True)
class RoaMap:
    """The outcome of every grid point for one controller."""

    controller: str
    x_axis: GridAxis
    y_axis: GridAxis
    settled: np.ndarray  # (ny, nx) bool
    diverged: np.ndarray  # (ny, nx) bool
    settling_time_s: np.ndarray  # (ny, nx), nan where not settled
    outside: np.ndarray  # (ny, nx) bool: the start is outside the normal form's domain

    @property
    def settled_fraction(self) -> float:
        """Fraction of the grid points that settled."""
        return float(np.mean(self.settled))

    def to_dict(self) -> dict:
        """Plain values: the axes, the fraction and every point's outcome (null: none)."""
        ts = np.where(np.isfinite(self.settling_time_s), self.settling_time_s, np.nan)
        return {"controller": self.controller,
                "x": {"name": self.x_axis.name, "values": self.x_axis.values.tolist()},
                "y": {"name": self.y_axis.name, "values": self.y_axis.values.tolist()},
                "settled_fraction": self.settled_fraction,
                "settled": self.settled.tolist(), "diverged": self.diverged.tolist(),
                "outside_domain": self.outside.tolist(),
                "settling_time_s": [[None if math.isnan(v) else float(v) for v in row]
                                    for row in ts]}


def roa_map(plant: str, controllers, scenario: str, x_axis: GridAxis, y_axis: GridAxis, *,
            t_final: float | None = None, dt: float = 1e-4) -> list[RoaMap]:
    """One map per controller over the grid ``x_axis`` x ``y_axis`` of initial states."""
    entry = plant_entry(plant)
    sc = entry.scenario(scenario)
    nominal = entry.params()
    true = sc.true_params(nominal)
    model = plant_for(true)
    names = list(model.state_names)
    for ax in (x_axis, y_axis):
        if ax.name not in names:
            raise ConfigError(f"--grid: {ax.name!r} is not a state of {plant}; choose from "
                              f"{', '.join(names)}")
    if x_axis.name == y_axis.name:
        raise ConfigError("--grid: the two axes must be different coordinates")
    ctrls = [make_controller(c, plant, nominal) for c in controllers]
    ix, iy = names.index(x_axis.name), names.index(y_axis.name)
    X, Y = np.meshgrid(x_axis.values, y_axis.values)
    x0 = np.tile(np.asarray(sc.x0, float), (X.size, 1))
    x0[:, ix] = X.ravel()
    x0[:, iy] = Y.ravel()
    nf = ctrls[0].normal_form if hasattr(ctrls[0], "normal_form") else model.normal_form()
    inside = np.asarray(nf.in_domain(x0), bool)
    tf = t_final if t_final is not None else sc.t_final
    dist = SineDisturbance(sc.disturbance_amplitude(nominal), sc.omega)
    maps = []
    shape = X.shape
    for name, ctrl in zip(controllers, ctrls, strict=True):
        settled = np.zeros(X.size, bool)
        diverged = ~inside.copy()
        ts = np.full(X.size, np.nan)
        idx = np.flatnonzero(inside)
        if idx.size:
            t = simulate([true] * idx.size, ctrl, x0[idx], t_final=tf, dt=dt,
                         stop_on_settle=True, disturbance=[dist] * idx.size)
            settled[idx] = np.asarray(t["settled"], bool)
            diverged[idx] = np.asarray(t["diverged"], bool)
            ts[idx] = np.asarray(t["settling_time_s"], float)
        maps.append(RoaMap(name, x_axis, y_axis, settled.reshape(shape),
                           diverged.reshape(shape), ts.reshape(shape), ~inside.reshape(shape)))
    return maps


def plot_roa(maps: list[RoaMap], path, *, title: str, units: dict,
             boundary: str | None = None) -> None:
    """Heat maps side by side: settling time where settled, red where diverged, grey where
    neither; the |q_u| = pi/2 boundary drawn on the axis named ``boundary``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    k = len(maps)
    fig, axes = plt.subplots(1, k, figsize=(4.6 * k + 1.2, 4.2), squeeze=False,
                             layout="constrained")
    vmax = max((np.nanmax(m.settling_time_s) for m in maps if np.any(m.settled)), default=1.0)
    im = None
    for ax, m in zip(axes[0], maps, strict=True):
        xa, ya = m.x_axis.values, m.y_axis.values
        ext = (xa[0], xa[-1], ya[0], ya[-1])
        fail = np.where(m.diverged, 1.0, np.where(m.settled, np.nan, 0.0))
        ax.imshow(fail, origin="lower", extent=ext, aspect="auto", interpolation="nearest",
                  cmap=ListedColormap(["0.75", "tab:red"]), vmin=0, vmax=1)
        ts = np.where(m.settled, m.settling_time_s, np.nan)
        im = ax.imshow(ts, origin="lower", extent=ext, aspect="auto", interpolation="nearest",
                       cmap="viridis", vmin=0.0, vmax=vmax)
        for line, axis in ((ax.axvline, m.x_axis), (ax.axhline, m.y_axis)):
            if axis.name == boundary:  # where the normal form ends: |q_u| = pi/2
                for b in (-math.pi / 2, math.pi / 2):
                    if axis.lo <= b <= axis.hi:
                        line(b, color="k", ls="--", lw=1)
        ax.set_title(f"{m.controller}: {100 * m.settled_fraction:.1f} % settled", fontsize=9)
        ax.set_xlabel(f"{m.x_axis.name}(0) ({units.get(m.x_axis.name, '')})")
        ax.set_ylabel(f"{m.y_axis.name}(0) ({units.get(m.y_axis.name, '')})")
    fig.colorbar(im, ax=axes[0].tolist(), label="settling time (s); red: diverged, "
                 "grey: neither")
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)
