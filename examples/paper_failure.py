"""Why the printed design diverges (docs/controller.md): remove its three causes one at a time.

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
    for scenario in ("near-upright", "paper-1"):
        print(f"\n{scenario}:")
        for label, change in VARIANTS.items():
            design = (ua.preset_design(change, entry) if isinstance(change, str)
                      else paper.with_(**change))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                m = run_scenario(scenario, controller=design).metrics
            outcome = (f"settled at {m.settling_time_s:.3f} s" if m.settled else
                       f"diverged at t = {m.divergence_time_s:.4g} s ({m.divergence_reason})"
                       if m.diverged else "bounded, not settled")
            print(f"  {label:48s} peak |u| = {m.peak_abs_u:9.4g} N m   {outcome}")


if __name__ == "__main__":
    main()
