"""
Why the printed design diverges
===============================

Why the printed design diverges (docs/controller.md): remove its three causes one at a time.

Run: python examples/paper_failure.py
"""

from __future__ import annotations

import warnings

import underact as ua
from underact.controllers.design import hurwitz_conditions, linear_analog_poles
from underact.scenarios import run_scenario

VARIANTS = {
    "paper (as printed)": {},
    "paper, Gamma = 0 (no adaptation)": {"gamma": 0.0},
    "paper, Gamma = 1e-4": {"gamma": 1e-4},
    "paper gains + chain scaling, Gamma = 1e-4": {"gamma": 1e-4, "chain_scaling": True},
    "tuned (pole placement + scaling + Gamma = 1e-4)": "tuned-nominal",
    "tuned, adapting a (the default)": "tuned",
}


def main() -> None:
    entry = ua.plant_entry("qube-servo-2")
    paper = ua.preset_design("paper", entry)
    print("paper gains:", paper.beta, "linear analog poles:",
          [f"{p:.3g}" for p in linear_analog_poles(paper.beta)])
    print("Routh-Hurwitz:", hurwitz_conditions(paper.beta))
    runs = {}
    for scenario in ("near-upright", "paper-1"):
        print(f"\n{scenario}:")
        for label, change in VARIANTS.items():
            design = (ua.preset_design(change, entry) if isinstance(change, str)
                      else paper.with_(**change))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = run_scenario(scenario, controller=design)
            m = r.metrics
            runs[scenario, label] = r
            outcome = (f"settled at {m.settling_time_s:.3f} s" if m.settled else
                       f"diverged at t = {m.divergence_time_s:.4g} s ({m.divergence_reason})"
                       if m.diverged else "bounded, not settled")
            print(f"  {label:48s} peak |u| = {m.peak_abs_u:9.4g} N m   {outcome}")
    plot(runs, "near-upright")


def plot(runs: dict, scenario: str):
    """The pendulum angle and the torque of every variant from ``scenario``, on log scales:
    the printed variants end where they diverge, within a second."""
    import matplotlib.pyplot as plt

    fig, (ax_phi, ax_u) = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
    for k, ((sc, label), r) in enumerate(runs.items()):
        if sc != scenario:
            continue
        style = "-" if label.startswith("tuned") else "--"
        color = f"C{k % 10}"
        ax_phi.semilogy(r.t, abs(r.x[:, 2]) + 1e-12, style, color=color, label=label)
        ax_u.semilogy(r.t, abs(r.u) + 1e-12, style, color=color)
        if r.metrics.diverged:  # where the run ended (the first ones after one step)
            ax_phi.plot(r.t[-1], abs(r.x[-1, 2]), "x", color=color, ms=9)
            ax_u.plot(r.t[-1], abs(r.u[-1]) + 1e-12, "x", color=color, ms=9)
    ax_phi.set(xlabel="t (s)", ylabel="|phi| (rad)", ylim=(1e-8, 10),
               title=f"{scenario}: pendulum angle (x: diverged)")
    ax_u.set(xlabel="t (s)", ylabel="|u| (N m)", ylim=(1e-6, 1e7),
             title="torque (dotted: the QUBE motor's 0.05 N m)")
    ax_u.axhline(0.05, color="k", lw=0.8, ls=":")
    fig.legend(loc="outside lower center", ncols=3, fontsize=8)
    return fig


if __name__ == "__main__":
    main()
