"""Every controller on every scenario: the side-by-side comparison the paper never made."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

from .._version import __version__
from ..controllers.registry import CONTROLLER_NAMES, make_controller
from ..plants.rotary_pendulum import plant_params
from ..scenarios import get_scenario, run_scenario
from ..simulation.result import SimulationResult
from .finite_time import lemma1_bound

__all__ = ["CompareRun", "run_compare", "COMPARE_KEYS", "write_compare"]

DEFAULT_SCENARIOS = ("paper-1", "paper-2", "near-upright")
DEFAULT_PLANTS = ("qube-servo-2", "rotpen")
COMPARE_KEYS = ("plant", "scenario", "controller", "settled", "settling_time_s", "peak_abs_u",
                "control_energy", "final_theta_hat_norm", "diverged", "divergence_time_s",
                "divergence_reason", "dt", "t_final", "ise_theta", "ise_phi",
                "residual_theta", "residual_phi", "saturated_fraction", "u_max",
                "lemma1_bound_s", "lemma1_note")


@dataclass(frozen=True)
class CompareRun:
    plant: str
    scenario: str
    controller: str
    result: SimulationResult
    u_max: float | None
    lemma1: object

    def record(self) -> dict:
        m = self.result.metrics
        rec = {"plant": self.plant, "scenario": self.scenario, "controller": self.controller,
               **self.result.summary(), "ise_theta": m.ise_theta, "ise_phi": m.ise_phi,
               "residual_theta": m.residual_theta, "residual_phi": m.residual_phi,
               "saturated_fraction": m.saturated_fraction, "u_max": self.u_max,
               "lemma1_bound_s": self.lemma1.bound_s, "lemma1_note": self.lemma1.reason}
        return {k: rec[k] for k in COMPARE_KEYS}


def run_compare(scenarios=DEFAULT_SCENARIOS, plants=DEFAULT_PLANTS,
                controllers=CONTROLLER_NAMES, *, u_max: float | None = None, dt: float = 1e-4,
                t_final: float | None = None, progress: bool = False) -> list[CompareRun]:
    """Run each controller on each scenario and plant (same nominal knowledge for all)."""
    for s in scenarios:
        get_scenario(s)  # fail early on a bad name
    runs = []
    for plant in plants:
        nominal = plant_params(plant)
        for sc in scenarios:
            for name in controllers:
                ctrl = make_controller(name, plant, nominal, u_max=u_max)
                res = run_scenario(sc, plant=plant, controller=ctrl, dt=dt, t_final=t_final,
                                   progress=progress)
                runs.append(CompareRun(plant, sc, res.config["controller_name"], res, u_max,
                                       lemma1_bound(res, ctrl)))
    return runs


def write_compare(out: Path, runs: list[CompareRun]) -> list[Path]:
    """compare.csv, compare.json, overlay plots and the log-decay plot."""
    from ..plotting import figure_decay, figure_overlay

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    records = [r.record() for r in runs]
    with open(out / "compare.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COMPARE_KEYS)
        w.writeheader()
        for rec in records:
            w.writerow({k: "" if v is None else v for k, v in rec.items()})
    (out / "compare.json").write_text(json.dumps({"version": __version__, "runs": records},
                                                 indent=2))
    paths = [out / "compare.csv", out / "compare.json"]
    keys = sorted({(r.plant, r.scenario) for r in runs})
    import matplotlib.pyplot as plt

    for plant, sc in keys:
        group = {r.controller: r.result for r in runs if (r.plant, r.scenario) == (plant, sc)}
        fig = figure_overlay(group, f"{sc} on {plant}")
        p = out / f"overlay_{plant}_{sc}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    decay_sc = "near-upright" if any(r.scenario == "near-upright" for r in runs) else keys[0][1]
    panels = {plant: {r.controller: r.result for r in runs
                      if r.plant == plant and r.scenario == decay_sc}
              for plant in dict.fromkeys(r.plant for r in runs)}
    fig = figure_decay(panels, decay_sc)
    p = out / "decay.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths
