"""Region of attraction maps: a grid over two initial coordinates, each run to settle or diverge.

Every grid point starts from the scenario's initial state with two coordinates replaced,
on the scenario's (true) plant with its disturbance; the run stops early once settled or
diverged. A point counts as in the region when the run settled within the horizon. The
settled-area fraction is the fraction of grid points that settled (points outside the
normal form's domain, |q_u| >= pi/2, count as not settled and are marked).

With ``loop`` a :class:`~underact.loops.RigLoop` (``roa --loop rig``) every point runs in
the rig's loop to the horizon and counts when it *balanced* (within 0.05 rad over the last
second): :func:`roa_map` on the rig's nominal unit with the scenario's perturbation,
:func:`roa_over_plants` on the draws with the rig's spread (unless the loop's ``spread``
is off). The maps' ``settled`` arrays then hold ``balanced`` and their ``success`` says so.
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

__all__ = ["GridAxis", "parse_axis", "RoaMap", "roa_map", "plot_roa", "RoaSpread",
           "roa_over_plants", "plot_roa_spread"]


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
    success: str = "settled"  # the loop's criterion: "settled" (ideal) or "balanced" (rig)

    @property
    def settled_fraction(self) -> float:
        """Fraction of the grid points that settled."""
        return float(np.mean(self.settled))

    def to_dict(self) -> dict:
        """Plain values: the axes, the fraction and every point's outcome (null: none)."""
        ts = np.where(np.isfinite(self.settling_time_s), self.settling_time_s, np.nan)
        return {"controller": self.controller, "success": self.success,
                "x": {"name": self.x_axis.name, "values": self.x_axis.values.tolist()},
                "y": {"name": self.y_axis.name, "values": self.y_axis.values.tolist()},
                "settled_fraction": self.settled_fraction,
                "settled": self.settled.tolist(), "diverged": self.diverged.tolist(),
                "outside_domain": self.outside.tolist(),
                "settling_time_s": [[None if math.isnan(v) else float(v) for v in row]
                                    for row in ts]}


def _grid_starts(model, sc, x_axis: GridAxis, y_axis: GridAxis, plant: str):
    names = list(model.state_names)
    for ax in (x_axis, y_axis):
        if ax.name not in names:
            raise ConfigError(f"--grid: {ax.name!r} is not a state of {plant}; choose from "
                              f"{', '.join(names)}")
    if x_axis.name == y_axis.name:
        raise ConfigError("--grid: the two axes must be different coordinates")
    ix, iy = names.index(x_axis.name), names.index(y_axis.name)
    X, Y = np.meshgrid(x_axis.values, y_axis.values)
    x0 = np.tile(np.asarray(sc.x0, float), (X.size, 1))
    x0[:, ix] = X.ravel()
    x0[:, iy] = Y.ravel()
    inside = np.asarray(model.normal_form().in_domain(x0), bool)
    return X, x0, inside


def _loop_batch(loop, entry, nominal, factors, seed: int, tf: float, dt: float):
    """(plants, simulate's loop keywords, success column) of one batch: the true plants
    from ``factors`` (one dict per run) in ``loop`` (None: the ideal loop, whose runs stop
    once settled; a rig's run to the horizon)."""
    if loop is None or loop.name == "ideal":
        return ([nominal.perturbed(**f) if f else nominal for f in factors],
                {"stop_on_settle": True}, "settled")
    lr = loop.runs(entry, nominal, factors, range(len(factors)), seed=seed,
                   n_total=len(factors), scenario=None, t_final=tf, dt=dt)
    return lr.plants, {"sensor": lr.sensors, "elements": lr.elements,
                       "observers": lr.observers}, "balanced"


def roa_map(plant: str, controllers, scenario: str, x_axis: GridAxis, y_axis: GridAxis, *,
            t_final: float | None = None, dt: float = 1e-4, progress=None,
            loop=None) -> list[RoaMap]:
    """One map per controller over the grid ``x_axis`` x ``y_axis`` of initial states.
    ``progress``: a RunProgress (advanced once per controller) or None. ``loop``: None
    (ideal) or a rig loop (its nominal unit: the rig's spread is not drawn here)."""
    import dataclasses

    entry = plant_entry(plant)
    sc = entry.scenario(scenario)
    nominal = entry.params()
    true = sc.true_params(nominal)
    model = plant_for(true)
    X, x0, inside = _grid_starts(model, sc, x_axis, y_axis, plant)
    if loop is not None and loop.name == "rig":
        loop.check_entry(entry)
        loop = dataclasses.replace(loop, spread=False)
    ctrls = [make_controller(c, plant, nominal) for c in controllers]
    tf = t_final if t_final is not None else sc.t_final
    dist = SineDisturbance(sc.disturbance_amplitude(nominal), sc.omega)
    maps = []
    shape = X.shape
    idx = np.flatnonzero(inside)
    # every start on the scenario's plant in the loop: built once, for every controller
    plants, kw, crit = _loop_batch(loop, entry, nominal, [dict(sc.perturbation)] * idx.size,
                                   0, tf, dt)
    for name, ctrl in zip(controllers, ctrls, strict=True):
        settled = np.zeros(X.size, bool)
        diverged = ~inside.copy()
        ts = np.full(X.size, np.nan)
        if idx.size:
            t = simulate(plants, ctrl, x0[idx], t_final=tf, dt=dt,
                         disturbance=[dist] * idx.size, **kw)
            settled[idx] = np.asarray(t[crit], bool)
            diverged[idx] = np.asarray(t["diverged"], bool)
            if crit == "settled":
                ts[idx] = np.asarray(t["settling_time_s"], float)
        if progress:
            progress.advance(X.size, f"grid, {name}")
        maps.append(RoaMap(name, x_axis, y_axis, settled.reshape(shape),
                           diverged.reshape(shape), ts.reshape(shape), ~inside.reshape(shape),
                           success=crit))
    return maps


def _extent(xa, ya):
    """imshow's extent with each cell centred on its grid value."""
    dx, dy = (xa[-1] - xa[0]) / (xa.size - 1), (ya[-1] - ya[0]) / (ya.size - 1)
    return (xa[0] - dx / 2, xa[-1] + dx / 2, ya[0] - dy / 2, ya[-1] + dy / 2)


def _frame(ax, m, units: dict, boundary: str | None) -> None:
    """The axes' labels with units, and the normal form's edge |q_u| = pi/2 dashed on the
    axis named ``boundary``."""
    for line, axis in ((ax.axvline, m.x_axis), (ax.axhline, m.y_axis)):
        if axis.name == boundary:
            for b in (-math.pi / 2, math.pi / 2):
                if axis.lo <= b <= axis.hi:
                    line(b, color="k", ls="--", lw=1)
    ax.set_xlabel(f"{m.x_axis.name}(0) ({units.get(m.x_axis.name, '')})")
    ax.set_ylabel(f"{m.y_axis.name}(0) ({units.get(m.y_axis.name, '')})")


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
    vmax = max((np.nanmax(m.settling_time_s) for m in maps
                if m.success == "settled" and np.any(m.settled)), default=1.0)
    im = None
    for ax, m in zip(axes[0], maps, strict=True):
        xa, ya = m.x_axis.values, m.y_axis.values
        ext = _extent(xa, ya)
        fail = np.where(m.diverged, 1.0, np.where(m.settled, np.nan, 0.0))
        ax.imshow(fail, origin="lower", extent=ext, aspect="auto", interpolation="nearest",
                  cmap=ListedColormap(["0.75", "tab:red"]), vmin=0, vmax=1)
        if m.success == "settled":
            ts = np.where(m.settled, m.settling_time_s, np.nan)
            im = ax.imshow(ts, origin="lower", extent=ext, aspect="auto",
                           interpolation="nearest", cmap="viridis", vmin=0.0, vmax=vmax)
        else:  # the rig: balanced or not, no settling time
            ax.imshow(np.where(m.settled, 1.0, np.nan), origin="lower", extent=ext,
                      aspect="auto", interpolation="nearest",
                      cmap=ListedColormap(["tab:blue"]), vmin=0, vmax=1)
        _frame(ax, m, units, boundary)
        ax.set_title(f"{m.controller}: {100 * m.settled_fraction:.1f} % {m.success}",
                     fontsize=9)
    if im is not None:
        fig.colorbar(im, ax=axes[0].tolist(), label="settling time (s); red: diverged, "
                     "grey: neither")
    else:  # the legend of the rig's colours under the title
        title += ("\nblue: balanced (|q_u| < 0.05 rad over the last second); red: diverged; "
                  "grey: neither")
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)


@dataclass(frozen=True)
class RoaSpread:
    """The grid over sampled plants for one controller: at each point the fraction of the
    plants from which the run settled, and each plant's settled fraction of the grid."""

    controller: str
    x_axis: GridAxis
    y_axis: GridAxis
    fraction: np.ndarray  # (ny, nx): fraction of the plants that settled from this start
    per_plant: np.ndarray  # (n_plants,): settled fraction of the grid on each plant
    outside: np.ndarray  # (ny, nx) bool
    uncertainty: float
    seed: int
    success: str = "settled"  # the loop's criterion: "settled" (ideal) or "balanced" (rig)

    @property
    def robust_fraction(self) -> float:
        """Fraction of the grid that settled on every sampled plant."""
        return float(np.mean(self.fraction == 1.0))

    def to_dict(self) -> dict:
        """Plain values: the axes, the fractions, and the per-plant settled fractions."""
        return {"controller": self.controller, "success": self.success,
                "uncertainty": self.uncertainty,
                "seed": self.seed, "plants": int(self.per_plant.size),
                "x": {"name": self.x_axis.name, "values": self.x_axis.values.tolist()},
                "y": {"name": self.y_axis.name, "values": self.y_axis.values.tolist()},
                "robust_fraction": self.robust_fraction,
                "per_plant_settled_fraction": self.per_plant.tolist(),
                "fraction_of_plants_settled": self.fraction.tolist(),
                "outside_domain": self.outside.tolist()}


def roa_over_plants(plant: str, controllers, scenario: str, x_axis: GridAxis,
                    y_axis: GridAxis, *, n_plants: int, uncertainty: float, seed: int = 0,
                    t_final: float | None = None, dt: float = 1e-4,
                    progress=None, loop=None) -> list[RoaSpread]:
    """The grid repeated on ``n_plants`` plants drawn like the Monte Carlo study's (every
    uncertain parameter uniform within +-``uncertainty``, run i from its own stream), the
    scenario's disturbance on each, the controller built on the nominal plant."""
    from ..registry import draw_factors

    if not (isinstance(n_plants, int) and n_plants >= 1):
        raise ConfigError(f"--plants: must be an integer >= 1, got {n_plants!r}")
    if not (math.isfinite(uncertainty) and 0 <= uncertainty < 1):
        raise ConfigError(f"--uncertainty: must lie in [0, 1), got {uncertainty!r}")
    entry = plant_entry(plant)
    sc = entry.scenario(scenario)
    nominal = entry.params()
    model = plant_for(nominal)
    X, x0, inside = _grid_starts(model, sc, x_axis, y_axis, plant)
    ctrls = [make_controller(c, plant, nominal) for c in controllers]
    fields = tuple(model.uncertain_fields)
    factors = draw_factors(fields, range(n_plants), level=uncertainty, seed=seed,
                           n_total=n_plants)
    tf = t_final if t_final is not None else sc.t_final
    if loop is not None and loop.name == "rig":
        loop.check_entry(entry)
    plants, kw, crit = _loop_batch(loop, entry, nominal,
                                   [dict(zip(fields, f.tolist(), strict=True)) for f in factors],
                                   seed, tf, dt)
    dist = SineDisturbance(sc.disturbance_amplitude(nominal), sc.omega)
    idx = np.flatnonzero(inside)
    # each plant's loop parts repeated over the grid, like its plant
    per_run = {k: ([v for v in vals for _ in range(idx.size)] if isinstance(vals, list)
                   else vals) for k, vals in kw.items()}
    out = []
    for name, ctrl in zip(controllers, ctrls, strict=True):
        settled = np.zeros((n_plants, X.size), bool)
        if idx.size:
            batch_plants = [p for p in plants for _ in range(idx.size)]
            t = simulate(batch_plants, ctrl, np.tile(x0[idx], (n_plants, 1)), t_final=tf,
                         dt=dt, disturbance=[dist] * len(batch_plants), **per_run)
            settled[:, idx] = np.asarray(t[crit], bool).reshape(n_plants, idx.size)
        if progress:
            progress.advance(n_plants * X.size, f"{n_plants} plants, {name}")
        out.append(RoaSpread(name, x_axis, y_axis, settled.mean(axis=0).reshape(X.shape),
                             settled.mean(axis=1), ~inside.reshape(X.shape),
                             float(uncertainty), int(seed), success=crit))
    return out


def plot_roa_spread(spreads: list[RoaSpread], path, *, title: str, units: dict,
                    boundary: str | None = None) -> None:
    """Per controller: the fraction of sampled plants that settle from each start (white:
    none, dark: all), the region that settles on every plant outlined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = len(spreads)
    fig, axes = plt.subplots(1, k, figsize=(4.6 * k + 1.2, 4.2), squeeze=False,
                             layout="constrained")
    im = None
    for ax, m in zip(axes[0], spreads, strict=True):
        xa, ya = m.x_axis.values, m.y_axis.values
        ext = _extent(xa, ya)
        im = ax.imshow(100 * m.fraction, origin="lower", extent=ext, aspect="auto",
                       interpolation="nearest", cmap="Blues", vmin=0, vmax=100)
        if np.any(m.fraction == 1.0) and not np.all(m.fraction == 1.0):
            # the outline along the cells' edges: the mask sampled finely, nearest cell
            def fine(v):
                d = (v[-1] - v[0]) / (v.size - 1)
                f = np.linspace(v[0] - d / 2, v[-1] + d / 2, 12 * v.size)
                return f, np.clip(np.rint((f - v[0]) / d).astype(int), 0, v.size - 1)
            (fx, ix), (fy, iy) = fine(xa), fine(ya)
            mask = (m.fraction == 1.0).astype(float)[np.ix_(iy, ix)]
            ax.contour(fx, fy, mask, levels=[0.5], colors="k", linewidths=1.2)
        _frame(ax, m, units, boundary)
        pp = m.per_plant
        ax.set_title(f"{m.controller}: {100 * m.robust_fraction:.1f} % {m.success} on all {pp.size} "
                     f"plants\n(per plant {100 * pp.min():.0f}-{100 * pp.max():.0f} %)",
                     fontsize=9)
    word = spreads[0].success if spreads else "settled"
    fig.colorbar(im, ax=axes[0].tolist(), label=f"sampled plants {word} (%); black: on all")
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)
