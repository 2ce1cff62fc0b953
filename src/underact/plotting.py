"""Figures of the paper (Fig. 2-5), the finite-time signature and the comparisons.

Every figure shows the part of the run that matters: the time axis ends a little after the
last run settled or diverged (the whole run when one neither settles nor diverges), a
diverged run is drawn up to its divergence and marked there with the reason, the settling
time is marked, and axes with different units are separate panels.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display is assumed
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import LogLocator, NullFormatter

from .simulation.table import SimulationResult

__all__ = ["position_symbols", "figure_states", "figure_control_and_z", "figure_z_and_control",
           "figure_finite_time", "figure_overlay", "figure_decay", "write_paper_figures",
           "time_window"]

_SYMBOL = {"theta": "θ", "phi": "φ", "x": "x"}
_STYLES = ("-", "--", "-.", ":")  # coincident curves stay visible
SETTLE_TOL = 1e-3  # the Settling observer's default band (rad, or m)


def _sym(res: SimulationResult, i: int) -> str:
    name = res.state_names[i] if res.state_names else f"x{i}"
    return _SYMBOL.get(name, name)


def position_symbols(res: SimulationResult) -> str:
    """The run's two positions as a title: "θ, φ" on the rotary pendulum."""
    return f"{_sym(res, 0)}, {_sym(res, 2)}"


def _unit(res: SimulationResult, i: int) -> str:
    return res.state_units[i] if res.state_units else ""


def _ylabel(res: SimulationResult, i: int) -> str:
    unit = _unit(res, i)
    return f"{_sym(res, i)} ({unit})" if unit else _sym(res, i)


def _ulabel(res: SimulationResult) -> str:
    return f"u ({res.input_unit})" if res.input_unit else "u"


def _title(res: SimulationResult, what: str) -> str:
    c = res.config
    return (f"{what}: {c.get('scenario', '?')}, {c.get('controller_name', '?')} controller, "
            f"{c.get('plant_name', '?')}")


def _event_time(res: SimulationResult) -> float | None:
    """When the run settled or diverged (None: neither)."""
    m = res.metrics
    if m.diverged:
        return float(m.divergence_time_s)
    if m.settled and m.settling_time_s is not None:
        return float(m.settling_time_s)
    return None


def time_window(results, *, margin: float = 1.0, minimum: float = 0.5) -> float:
    """End of the time axis: a margin after the last settling or divergence, at least
    ``minimum``; the whole horizon when a run neither settled nor diverged."""
    results = list(results)
    horizon = max(float(r.t[-1]) if r.t.size else 0.0 for r in results)
    events = [_event_time(r) for r in results]
    if any(e is None for e in events):
        return max(horizon, minimum)
    last = max(events)
    if all(r.metrics.diverged for r in results):  # show the way to the divergence
        return max(1.5 * last, 1e-4)
    return min(max(last + margin, minimum), max(horizon, minimum))


def _mark_events(ax, res: SimulationResult, *, text: bool = True, color="r") -> None:
    m = res.metrics
    if m.diverged:
        t = float(m.divergence_time_s)
        ax.axvline(t, color=color, ls="--", lw=1)
        if text:
            ax.text(t, 0.97, f"diverged at {t:.3g} s: {m.divergence_reason} ",
                    transform=ax.get_xaxis_transform(), color=color, va="top", ha="right",
                    fontsize=7)
    elif m.settled and m.settling_time_s is not None:
        t = float(m.settling_time_s)
        ax.axvline(t, color="g", ls=":", lw=1)
        if text:
            ax.text(t, 0.97, f" settled at {t:.3g} s (|q| < {SETTLE_TOL:g} after)",
                    transform=ax.get_xaxis_transform(), color="g", va="top", fontsize=7)
    elif text and res.t.size:
        ax.text(0.99, 0.97, f"not settled in {float(res.t[-1]):.3g} s (bounded residual)",
                transform=ax.transAxes, color="0.3", va="top", ha="right", fontsize=7)


def _finish(fig, axes, title: str, t_end: float, res: SimulationResult | None = None):
    for ax in np.ravel(axes):
        ax.grid(True, alpha=0.3)
        ax.set_xlim(0.0, t_end)
    note = ""
    if res is not None and res.t.size and t_end < float(res.t[-1]) - 1e-12:
        note = f" (first {t_end:.3g} s of {float(res.t[-1]):.3g} s)"
    if res is not None and res.metrics.diverged and res.t.size < 50:
        note += (f"\nthe run diverged at {res.metrics.divergence_time_s:.3g} s; "
                 f"{res.t.size} stored sample{'s' if res.t.size != 1 else ''} before that")
    fig.suptitle(title + note, fontsize=10)
    fig.tight_layout()
    return fig


def _theta_norm_panel(ax, res: SimulationResult) -> None:
    if res.theta_hat.shape[-1] == 0:
        ax.text(0.5, 0.5, "no adaptive weights", ha="center", va="center",
                transform=ax.transAxes, fontsize=8)
        return
    ax.plot(res.t, res.theta_hat_norm, color="C4", **_pts(res))
    ax.set_ylabel("‖Θ̂‖")


def _pts(res: SimulationResult) -> dict:
    """Markers on the samples of a short (diverged) run, so that one sample still shows."""
    return {"marker": "o", "ms": 3} if res.t.size < 50 else {}


def figure_states(res: SimulationResult, title: str):
    """Fig. 2 / Fig. 4: q_a(t), q_u(t), u(t) and ||Theta_hat||(t), settling or divergence
    marked, on the part of the run that matters."""
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(7.5, 8))
    axes[0].plot(res.t, res.x[:, 0], **_pts(res))
    axes[0].set_ylabel(_ylabel(res, 0))
    axes[1].plot(res.t, res.x[:, 2], color="C1", **_pts(res))
    axes[1].set_ylabel(_ylabel(res, 2))
    axes[2].plot(res.t, res.u, color="k", lw=1, **_pts(res))
    axes[2].set_ylabel(_ulabel(res))
    _theta_norm_panel(axes[3], res)
    axes[3].set_xlabel("t (s)")
    for i, ax in enumerate(axes):
        _mark_events(ax, res, text=i == 0)
    return _finish(fig, axes, _title(res, title), time_window([res]), res)


def _z_groups(res: SimulationResult) -> list[tuple[str, list[int]]]:
    """Normal coordinates grouped by unit: z1, z3 as q_a, q_u; z2, z4 as their rates."""
    units = list(res.z_units) or [""] * 4
    groups: dict[str, list[int]] = {}
    for i, u in enumerate(units):
        groups.setdefault(u, []).append(i)
    return list(groups.items())


def figure_control_and_z(res: SimulationResult, title: str):
    """Fig. 3: (a) u(t), (b) the normal coordinates z of eq. (7), one panel per unit."""
    groups = _z_groups(res)
    z = res.z
    fig, axes = plt.subplots(1 + len(groups), 1, sharex=True, figsize=(7.5, 2.2 + 2 * len(groups)))
    axes[0].plot(res.t, res.u, color="k", lw=1)
    axes[0].set_ylabel(_ulabel(res))
    axes[0].set_title("(a) control input", fontsize=9, loc="left")
    for k, (unit, idx) in enumerate(groups):
        ax = axes[1 + k]
        for i in idx:
            ax.plot(res.t, z[:, i], color=f"C{i}", label=f"z{i + 1}")
        ax.set_ylabel(f"z ({unit})" if unit else "z")
        ax.legend(fontsize=8, ncol=len(idx))
        ax.set_title(f"({'bcdef'[k]}) normal coordinates (eq. 7)", fontsize=9, loc="left")
    axes[-1].set_xlabel("t (s)")
    for i, ax in enumerate(axes):
        _mark_events(ax, res, text=i == 0)
    return _finish(fig, axes, _title(res, title), time_window([res]), res)


def figure_z_and_control(res: SimulationResult, title: str):
    """Fig. 5: (a-d) z_1..z_4(t), each with its unit, (e) u(t), (f) ||Theta_hat||(t)."""
    z = res.z
    fig, axes = plt.subplots(6, 1, sharex=True, figsize=(7.5, 10))
    for i in range(4):
        axes[i].plot(res.t, z[:, i], color=f"C{i}")
        unit = res.z_units[i] if res.z_units else ""
        axes[i].set_ylabel(f"z{i + 1} ({unit})" if unit else f"z{i + 1}")
        axes[i].set_title(f"({'abcd'[i]})", fontsize=8, loc="left")
    axes[4].plot(res.t, res.u, color="k", lw=1)
    axes[4].set_ylabel(_ulabel(res))
    axes[4].set_title("(e)", fontsize=8, loc="left")
    _theta_norm_panel(axes[5], res)
    axes[5].set_title("(f)", fontsize=8, loc="left")
    axes[5].set_xlabel("t (s)")
    for i, ax in enumerate(axes):
        _mark_events(ax, res, text=i == 0)
    return _finish(fig, axes, _title(res, title), time_window([res]), res)


def _log_limits(values, floor: float = 1e-16) -> tuple[float, float]:
    v = np.concatenate([np.ravel(np.abs(a)) for a in values])
    v = v[np.isfinite(v) & (v > floor)]
    if v.size == 0:
        return floor, 1.0
    return 10 ** math.floor(math.log10(v.min())), 10 ** math.ceil(math.log10(v.max()))


def _log_ticks(ax) -> None:
    ax.yaxis.set_major_locator(LogLocator(base=10.0, numticks=8))
    ax.yaxis.set_minor_formatter(NullFormatter())


def figure_finite_time(results: dict[str, SimulationResult]):
    """log |q_a|, |q_u| against t: a finite-time law drops ever faster (docs/controller.md);
    the log axis spans the data."""
    fig, axes = plt.subplots(1, len(results), figsize=(6 * len(results), 4.2), squeeze=False)
    floor = 1e-16
    for ax, (label, res) in zip(axes[0], results.items(), strict=True):
        a, b = _sym(res, 0), _sym(res, 2)
        curves = [np.abs(res.x[:, 0]), np.abs(res.x[:, 2]),
                  np.linalg.norm(res.x[:, [0, 2]], axis=1)]
        ax.semilogy(res.t, np.maximum(curves[0], floor), label=f"|{a}|")
        ax.semilogy(res.t, np.maximum(curves[1], floor), label=f"|{b}|")
        ax.semilogy(res.t, np.maximum(curves[2], floor), "k--", lw=0.8, label=f"‖({a}, {b})‖")
        ax.axhline(SETTLE_TOL, color="gray", ls=":", lw=0.8, label="settling band")
        _mark_events(ax, res, text=False)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("t (s)")
        lo, hi = _log_limits(curves, floor)
        ax.set_ylim(lo, max(hi, 10 * SETTLE_TOL))
        ax.set_xlim(0.0, float(res.t[-1]))
        _log_ticks(ax)
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel(f"{_unit(next(iter(results.values())), 0) or 'rad'} (log scale)")
    sep = " " if len(results) > 1 else "\n"
    fig.suptitle("Finite-time signature: the error falls ever faster" + sep
                 + "down to the floor set by dt", fontsize=10)
    fig.tight_layout()
    return fig


def figure_overlay(results: dict[str, SimulationResult], title: str):
    """q_a, q_u, u and |u| (log) of several controllers on one scenario.

    The u panel is linear and scaled to the runs that did not diverge; |u| on a log axis
    shows every run, the diverged ones too. A diverged run ends in a cross at its
    divergence (named in the legend with its time); curves that coincide are told apart
    by their line style.
    """
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8.5, 9))
    t_end = time_window(results.values())
    u_ok = []
    for i, (name, res) in enumerate(results.items()):
        m = res.metrics
        label = name + (f" (diverged at {m.divergence_time_s:.3g} s)" if m.diverged else "")
        style = {"color": f"C{i}", "lw": 1.6 - 0.25 * (i % 4), "ls": _STYLES[i % 4],
                 "label": label}
        for ax, y in ((axes[0], res.x[:, 0]), (axes[1], res.x[:, 2]), (axes[2], res.u)):
            ax.plot(res.t, y, **style)
            if m.diverged and res.t.size:
                ax.plot(res.t[-1], y[-1], "x", color=f"C{i}", ms=7, mew=2)
        axes[3].semilogy(res.t, np.maximum(np.abs(res.u), 1e-12), **style)
        if not m.diverged:
            win = res.t <= t_end
            u_ok.append(np.abs(res.u[win]))
    first = next(iter(results.values()))
    axes[0].set_ylabel(_ylabel(first, 0))
    axes[1].set_ylabel(_ylabel(first, 2))
    axes[2].set_ylabel(_ulabel(first))
    axes[3].set_ylabel(f"|u| ({first.input_unit})" if first.input_unit else "|u|")
    axes[3].set_xlabel("t (s)")
    if u_ok:
        top = max(float(np.max(v)) if v.size else 0.0 for v in u_ok)
        if top > 0:
            axes[2].set_ylim(-1.15 * top, 1.15 * top)
            axes[2].set_title("linear, scaled to the runs that did not diverge", fontsize=8,
                              loc="left")
    lo, hi = _log_limits([np.abs(r.u) for r in results.values()], 1e-12)
    axes[3].set_ylim(max(lo, 1e-12), hi)
    _log_ticks(axes[3])
    axes[0].legend(fontsize=8, ncol=2)
    return _finish(fig, axes, title, t_end, first)


def figure_decay(panels: dict[str, dict[str, SimulationResult]]):
    """log ||(q_a, q_u)|| against t for every controller: finite time drops, LQR is a line."""
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.5), squeeze=False)
    # one style per controller across the panels (a plant may lack one, e.g. tuned-nominal)
    order = list(dict.fromkeys(name for results in panels.values() for name in results))
    for ax, (plant, results) in zip(axes[0], panels.items(), strict=True):
        for name, res in results.items():
            i = order.index(name)
            n = np.maximum(np.linalg.norm(res.x[:, [0, 2]], axis=1), 1e-16)
            label = name + (" (diverged)" if res.metrics.diverged else "")
            ax.semilogy(res.t, n, color=f"C{i}", lw=1.2, ls=_STYLES[i % 4], label=label)
        ax.set_title(plant, fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylim(1e-12, 10)
        _log_ticks(ax)
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("‖(q_a, q_u)‖ (log scale)")
    sep = " " if len(panels) > 1 else "\n"
    fig.suptitle("Decay of the error: exponential (straight line) against finite time" + sep
                 + "(ever steeper, down to the floor set by dt)", fontsize=10)
    fig.tight_layout()
    return fig


def write_paper_figures(out: Path, scen1: SimulationResult, scen2: SimulationResult,
                        finite_time: dict[str, SimulationResult]) -> list[Path]:
    """Write fig2.png ... fig5.png and finite_time.png into ``out``; return the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs = {
        "fig2.png": figure_states(scen1, "Fig. 2"),
        "fig3.png": figure_control_and_z(scen1, "Fig. 3"),
        "fig4.png": figure_states(scen2, "Fig. 4"),
        "fig5.png": figure_z_and_control(scen2, "Fig. 5"),
        "finite_time.png": figure_finite_time(finite_time),
    }
    paths = []
    for name, fig in figs.items():
        p = out / name
        fig.savefig(p, dpi=120)
        plt.close(fig)
        paths.append(p)
    return paths
