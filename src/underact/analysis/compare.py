"""Every controller on every scenario: the side-by-side comparison the paper never made."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from .._version import __version__
from ..controllers.files import COMPARE_ORDER, make_controller
from ..registry import controller_names, plant_entry, plant_names
from ..scenarios import run_scenario
from ..simulation.table import SimulationResult
from .finite_time import lemma1_bound

__all__ = ["CompareRun", "run_compare", "write_compare", "default_controllers",
           "default_plants", "available_controllers", "rig_plants", "compare_controllers",
           "check_loop"]

BASE_KEYS = ("plant", "scenario", "controller", "settled", "settling_time_s", "peak_abs_u",
             "control_energy", "final_theta_hat_norm", "diverged", "divergence_time_s",
             "divergence_reason", "dt", "t_final")


def default_plants() -> tuple[str, ...]:
    """Every registered plant, in registration order."""
    return plant_names()


def default_controllers() -> list[str]:
    """The six of the comparison, then any other registered controller that asks to be
    compared (the ``hardware`` preset does not: it is made for the realistic loop)."""
    from ..registry import controller_entry

    names = [n for n in controller_names() if controller_entry(n).compare]
    return [n for n in COMPARE_ORDER if n in names] + [n for n in names if n not in COMPARE_ORDER]


@dataclass(frozen=True)
class CompareRun:
    """One run of the comparison: which plant, scenario and controller, the simulated result,
    the saturation limit it ran under (None: none) and its Lemma 1 bound."""

    plant: str
    scenario: str
    controller: str
    result: SimulationResult
    u_max: float | None
    lemma1: object
    loop: str = "ideal"

    def record(self) -> dict:
        """The run's summary, every position's ISE and residual, saturation, Lemma 1, the
        loop it ran in and, on the rig, ``balanced`` with its residuals."""
        m = self.result.metrics
        rec = {"plant": self.plant, "scenario": self.scenario, "controller": self.controller,
               "loop": self.loop, **{k: m.get(k) for k in BASE_KEYS[3:]}}
        if "balanced" in m:
            rec["balanced"] = m["balanced"]
            rec.update({k: v for k, v in m.items() if k.startswith("balance_residual_")})
        names = [self.result.state_names[i] for i in (0, 2)]
        rec["positions"] = names
        for n in names:
            rec[f"ise_{n}"] = m.get(f"ise_{n}")
        for n in names:
            rec[f"residual_{n}"] = m.get(f"residual_{n}")
        rec.update({"saturated_fraction": m.get("saturated_fraction"), "u_max": self.u_max,
                    "lemma1_bound_s": self.lemma1.bound_s, "lemma1_note": self.lemma1.reason})
        return rec


def available_controllers(plant: str) -> list[str]:
    """:func:`default_controllers` less the presets ``plant`` has no design for."""
    from ..errors import NotAvailableError

    out = []
    nominal = plant_entry(plant).params()
    for name in default_controllers():
        try:
            make_controller(name, plant, nominal)
        except NotAvailableError:
            continue
        out.append(name)
    return out


def rig_plants() -> tuple[str, ...]:
    """The registered plants that have a rig (a motor and encoders in their entry)."""
    from ..loops import RigLoop

    return tuple(p for p in plant_names() if RigLoop.has_rig(plant_entry(p)))


def check_loop(loop, u_max) -> bool:
    """True on the rig; a ConfigError for ``u_max`` there (the amplifier is the limit)."""
    from ..errors import ConfigError

    rig = loop is not None and loop.name == "rig"
    if rig and u_max is not None:
        raise ConfigError("--u-max: not with --loop rig (the rig's amplifier is the limit)")
    return rig


def compare_controllers(plant: str, loop_name: str = "ideal") -> list[str]:
    """The controllers compared by default on ``plant``: :func:`available_controllers`, and
    on the rig the plant's rig design first where it is not among them (``hardware``)."""
    from ..controllers.presets import default_controller

    names = available_controllers(plant)
    own = default_controller(plant_entry(plant), loop_name)
    return names if own in names else [own, *names]


def run_compare(scenarios=None, plants=None, controllers=None, *,
                u_max: float | None = None, dt: float = 1e-4, t_final: float | None = None,
                progress: bool = False, into: list | None = None,
                loop=None) -> list[CompareRun]:
    """Run each controller on each scenario and plant (same nominal knowledge for all).

    ``plants`` None: every registered plant (on the rig, those with one:
    :func:`rig_plants`). ``scenarios`` None: each plant's own (``reproduce`` scenarios);
    otherwise every plant must have them. ``controllers`` None: :func:`default_controllers`,
    leaving out on each plant a preset it has no design for (``tuned-nominal`` where the
    default was robust from the start), and on the rig adding the plant's rig design
    (``hardware``); a controller named explicitly must exist for every plant. ``loop``: None
    or an ideal loop, or a :class:`~underact.loops.RigLoop`, whose nominal unit every run is
    on (``run_scenario``; ``u_max`` must then be None: the amplifier is the limit). ``into``
    (optional) receives each run as soon as it is complete, so a caller that is interrupted
    keeps the runs already done.
    """
    rig = check_loop(loop, u_max)
    loop_name = loop.name if loop is not None else "ideal"
    plants = (rig_plants() if rig else default_plants()) if plants is None else plants
    entries = [plant_entry(p) for p in plants]
    for e in entries:
        if rig:
            loop.check_entry(e)
        for s in scenarios or ():
            e.scenario(s)  # fail early on a bad name
    runs = [] if into is None else into
    for e in entries:
        nominal = e.params()
        names = (compare_controllers(e.name, loop_name) if controllers is None
                 else list(controllers))
        for sc in scenarios or e.reproduce_scenarios:
            for name in names:
                ctrl = make_controller(name, e.name, nominal, u_max=u_max)
                res = run_scenario(sc, plant=e.name, controller=ctrl, dt=dt, t_final=t_final,
                                   progress=progress, loop=loop)
                runs.append(CompareRun(e.name, sc, res.config["controller_name"], res, u_max,
                                       lemma1_bound(res, ctrl), loop_name))
    return runs


def _csv_value(v):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, list):
        return " ".join(map(str, v))
    return v


def write_compare(out: Path, runs: list[CompareRun]) -> list[Path]:
    """compare.csv, compare.json, overlay plots and the log-decay plot."""
    import csv

    from ..plotting import figure_decay, figure_overlay

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    records = [r.record() for r in runs]
    keys = list(dict.fromkeys(k for rec in records for k in rec))
    with open(out / "compare.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for rec in records:
            w.writerow({k: _csv_value(rec.get(k)) for k in keys})
    (out / "compare.json").write_text(json.dumps({"version": __version__, "runs": records},
                                                 indent=2))
    paths = [out / "compare.csv", out / "compare.json"]
    groups = list(dict.fromkeys((r.plant, r.scenario) for r in runs))
    # every figure says its loop: the rig's runs are on its nominal unit
    where = ", rig loop (nominal unit)" if any(r.loop == "rig" for r in runs) else ""
    import matplotlib.pyplot as plt

    for plant, sc in groups:
        group = {r.controller: r.result for r in runs if (r.plant, r.scenario) == (plant, sc)}
        fig = figure_overlay(group, f"{sc} on {plant}{where}")
        p = out / f"overlay_{plant}_{sc}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    panels = {}
    for plant in dict.fromkeys(r.plant for r in runs):
        scs = [r.scenario for r in runs if r.plant == plant]
        sc = "near-upright" if "near-upright" in scs else scs[0]
        panels[f"{sc} on {plant}{where}"] = {r.controller: r.result for r in runs
                                      if r.plant == plant and r.scenario == sc}
    fig = figure_decay(panels)
    p = out / "decay.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths
