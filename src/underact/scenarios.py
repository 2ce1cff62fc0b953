"""The paper's simulation scenarios (Section 4; SPEC.md section 6; PARAMETERS.md).

=================  ==============================================================
name               what
=================  ==============================================================
paper-1            uncertain plant (fixed factors of PARAMETERS.md), no disturbance,
                   x(0) = [-pi/4, 0, pi/3, 0], 10 s
paper-2            paper-1 plus F_d = A sin(2t), A = 0.2 m g l (nominal)
paper-2-literal    paper-1 plus the paper's literal F_d = 1 N m sin(2t)
near-upright       uncertain plant, x(0) = [0, 0, 0.2, 0], 10 s: the robust case
=================  ==============================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .controllers.baselines import Saturated
from .controllers.finite_time import FiniteTimeController, FiniteTimeDesign
from .controllers.registry import controller_from_dict, make_controller
from .errors import ConfigError
from .plants.rotary_pendulum import PAPER1_PERTURBATION, RotaryPendulumParams, plant_params
from .simulation.result import SimulationResult
from .simulation.simulate import Disturbance, simulate

__all__ = ["Scenario", "SCENARIOS", "get_scenario", "run_scenario", "simulate_from_config"]

PAPER_X0 = (-math.pi / 4, 0.0, math.pi / 3, 0.0)  # Section 4 of the paper


@dataclass(frozen=True, slots=True)
class Scenario:
    """Initial state, true-plant perturbation and disturbance of one experiment."""

    name: str
    description: str
    x0: tuple = PAPER_X0
    t_final: float = 10.0  # s
    perturbation: tuple = field(default_factory=lambda: tuple(PAPER1_PERTURBATION.items()))
    disturbance_mgl: float = 0.0  # amplitude A as a multiple of the nominal m g l
    disturbance_abs: float | None = None  # absolute amplitude (N m); overrides disturbance_mgl
    omega: float = 2.0  # rad/s

    def true_plant(self, nominal: RotaryPendulumParams) -> RotaryPendulumParams:
        """The simulated (true) plant: the nominal one times the scenario's factors."""
        return nominal.perturbed(**dict(self.perturbation)) if self.perturbation else nominal

    def disturbance(self, nominal: RotaryPendulumParams) -> Disturbance:
        amp = (self.disturbance_abs if self.disturbance_abs is not None
               else self.disturbance_mgl * nominal.mgl)
        return Disturbance(amplitude=float(amp), omega=self.omega)


SCENARIOS = {
    s.name: s
    for s in (
        Scenario("paper-1", "uncertain plant, no disturbance (paper scenario 1)"),
        Scenario("paper-2", "uncertain plant, F_d = 0.2 mgl sin 2t (paper scenario 2, scaled)",
                 disturbance_mgl=0.2),
        Scenario("paper-2-literal", "uncertain plant, F_d = 1 N m sin 2t (the paper's literal "
                 "amplitude)", disturbance_abs=1.0),
        Scenario("near-upright", "uncertain plant, phi(0) = 0.2 rad (the robust case)",
                 x0=(0.0, 0.0, 0.2, 0.0)),
    )
}


def get_scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"scenario: unknown scenario {name!r}; choose one of "
                          f"{', '.join(SCENARIOS)}") from None


def run_scenario(
    scenario: str | Scenario,
    *,
    plant: str = "qube-servo-2",
    controller="tuned",
    u_max: float | None = None,
    dt: float = 1e-4,
    t_final: float | None = None,
    damping: bool = False,
    model: str = "reduced",
    save_every: int = 10,
    progress: bool = False,
    literal_disturbance: bool = False,
) -> SimulationResult:
    """Run one scenario on a named plant with a named controller, a design or a controller.

    ``controller`` is a name of :data:`CONTROLLER_NAMES` or a ``.toml`` design file, a
    :class:`FiniteTimeDesign`, or a controller object built on the plant's nominal model.
    ``u_max`` wraps the controller in actuator saturation.
    ``literal_disturbance`` replaces a scenario's scaled disturbance by the paper's
    literal 1 N m (only for scenarios that have a disturbance).
    """
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    nominal = plant_params(plant, damping=damping, model=model)
    if isinstance(controller, str):
        ctrl = make_controller(controller, plant, nominal)
    elif isinstance(controller, FiniteTimeDesign):
        ctrl = FiniteTimeController(controller, nominal, warn=False)
    else:  # a controller object, built on this plant's nominal parameters
        ctrl = controller
    if u_max is not None:
        ctrl = Saturated(ctrl, u_max)
    dist = sc.disturbance(nominal)
    if literal_disturbance and (sc.disturbance_mgl or sc.disturbance_abs):
        dist = Disturbance(amplitude=1.0, omega=sc.omega)
    info = {"scenario": sc.name, "plant_name": plant, "controller_name": ctrl.name,
            "label": f"{sc.name}/{ctrl.name}"}
    return simulate(sc.true_plant(nominal), ctrl, np.asarray(sc.x0, float),
                    t_final=sc.t_final if t_final is None else t_final, dt=dt,
                    disturbance=dist, save_every=save_every, progress=progress, info=info)


def simulate_from_config(cfg: dict, *, progress: bool = False) -> SimulationResult:
    """Re-run a simulation from the ``config`` a result saved (``result.config``)."""
    try:
        plant = RotaryPendulumParams(**cfg["plant"])
        ctrl = None
        if cfg.get("controller") is not None:
            c = dict(cfg["controller"])
            nominal = RotaryPendulumParams(**c.pop("nominal_plant"))
            ctrl = controller_from_dict(c, nominal)
        info = {k: cfg[k] for k in ("scenario", "plant_name", "controller_name") if k in cfg}
        return simulate(plant, ctrl, np.asarray(cfg["x0"], float), t_final=cfg["t_final"],
                        dt=cfg["dt"], disturbance=Disturbance(**cfg["disturbance"]),
                        save_every=cfg["save_every"], settle_tol=cfg["settle_tol"],
                        settle_hold=cfg["settle_hold"], residual_window=cfg["residual_window"],
                        progress=progress, info=info)
    except KeyError as exc:
        raise ConfigError(f"config: missing field {exc.args[0]!r}") from None
    except TypeError as exc:
        raise ConfigError(f"config: {exc}") from None
