"""Running a plant's named scenarios (each plant registers its own; see ``underact list``).

The rotary pendulum's are the paper's (Section 4):

=================  ==============================================================
name               what
=================  ==============================================================
paper-1            uncertain plant (fixed factors), no disturbance,
                   x(0) = [-pi/4, 0, pi/3, 0], 10 s
paper-2            paper-1 plus F_d = A sin(2t), A = 0.2 m g l (nominal)
paper-2-literal    paper-1 plus the paper's literal F_d = 1 N m sin(2t)
near-upright       uncertain plant, x(0) = [0, 0, 0.2, 0], 10 s: the robust case
swing-up           nominal plant hanging at rest, x(0) = [0, 0, pi, 0]: an energy
                   swing-up (``SwingUpCatch``) in charge until the controller catches
=================  ==============================================================
"""

from __future__ import annotations

import numpy as np

from .controllers.files import controller_from_dict, make_controller
from .controllers.finite_time import FiniteTimeController, FiniteTimeDesign
from .controllers.wrapped import Saturated
from .disturbances.sine import SineDisturbance
from .errors import ConfigError
from .registry import Scenario, kind_class, plant_entry
from .simulation.simulate import simulate
from .simulation.table import SimulationResult

__all__ = ["Scenario", "get_scenario", "run_scenario", "run_scenario_mujoco",
           "simulate_from_config", "scenario_names"]


def get_scenario(name: str, plant: str = "qube-servo-2") -> Scenario:
    """A named scenario of a named plant."""
    return plant_entry(plant).scenario(name)


def scenario_names(plant: str = "qube-servo-2") -> tuple[str, ...]:
    """The names of a named plant's scenarios."""
    return tuple(plant_entry(plant).scenarios)


def run_scenario(
    scenario: str | Scenario,
    *,
    plant: str = "qube-servo-2",
    controller="tuned",
    u_max: float | None = None,
    elements: tuple = (),
    dt: float = 1e-4,
    t_final: float | None = None,
    damping: bool = False,
    model: str | None = None,
    save_every: int = 10,
    progress: bool = False,
    literal_disturbance: bool = False,
    loop=None,
) -> SimulationResult:
    """Run one scenario of a named plant with a named controller, a design or a controller.

    ``controller`` is a registered name (``underact list``) or a ``.toml`` design file, a
    :class:`FiniteTimeDesign`, or a controller object built on the plant's nominal model.
    ``u_max`` wraps the controller in actuator saturation; ``elements`` adds loop elements.
    ``literal_disturbance`` replaces a scenario's scaled disturbance by the paper's literal
    1 N m (only for scenarios that have a disturbance). ``loop``: None or an
    :class:`~underact.loops.IdealLoop` for the ideal loop; a :class:`~underact.loops.RigLoop`
    runs the rig's unit (its nominal one with ``spread=False``, else the draw of run 0 of
    seed 0) with the scenario's perturbation, and judges it ``balanced``.
    """
    _, sc, ctrl, true, x0, elements, dist, tf = _scenario_parts(
        scenario, plant, controller, u_max, elements, t_final, damping, model,
        literal_disturbance)
    sensor = observers = None
    if loop is not None and loop.name == "rig":
        entry = plant_entry(plant)
        lr = loop.runs(entry, entry.params(), [dict(sc.perturbation)], [0], seed=0,
                       n_total=1, scenario=None, t_final=tf, dt=dt)
        true, sensor, observers = lr.plants[0], lr.sensors[0], lr.observers
        elements = tuple(elements) + lr.elements[0]  # the scenario's first, then the rig's
    table = simulate(true, ctrl, x0, elements=elements, disturbance=dist, t_final=tf, dt=dt,
                     save_every=save_every, progress=progress, sensor=sensor,
                     observers=observers,
                     labels={"scenario": sc.name, "plant_name": plant,
                             "label": f"{sc.name}/{ctrl.name}"})
    res = table.run(0)
    res.config.update({"scenario": sc.name, "plant_name": plant, "controller_name": ctrl.name,
                       "loop": (loop.to_dict() if loop is not None else {"name": "ideal"})})
    return res


def run_scenario_mujoco(scenario: str | Scenario, *, plant: str = "qube-servo-2",
                        controller="tuned", u_max: float | None = None, elements: tuple = (),
                        dt: float = 1e-4, t_final: float | None = None, damping: bool = False,
                        model: str | None = None, save_every: int = 100,
                        literal_disturbance: bool = False):
    """The same run as :func:`run_scenario` (the same plant, controller, elements,
    disturbance and observers) on MuJoCo: a :class:`~underact.physics.mujoco.MujocoRun`."""
    from .physics.mujoco import simulate_mujoco

    _, sc, ctrl, true, x0, elements, dist, tf = _scenario_parts(
        scenario, plant, controller, u_max, elements, t_final, damping, model,
        literal_disturbance)
    return simulate_mujoco(true, x0, t_final=tf, dt=dt, controller=ctrl, elements=elements,
                           disturbance=dist, save_every=save_every)


def _scenario_parts(scenario, plant, controller, u_max, elements, t_final, damping, model,
                    literal_disturbance):
    """What a scenario's run is made of: (entry, scenario, controller, true plant, x0,
    elements (the scenario's own first, e.g. a swing-up), disturbance, horizon)."""
    from .elements.swing_up import scenario_elements

    entry = plant_entry(plant)
    sc = entry.scenario(scenario) if isinstance(scenario, str) else scenario
    options = {} if model is None else {"model": model}
    nominal = entry.params(damping=damping, **options)
    if isinstance(controller, str):
        ctrl = make_controller(controller, plant, nominal)
    elif isinstance(controller, FiniteTimeDesign):
        ctrl = FiniteTimeController(controller, nominal, warn=False)
    else:  # a controller object, built on this plant's nominal parameters
        ctrl = controller
    if u_max is not None:
        ctrl = Saturated(ctrl, u_max)
    amp = sc.disturbance_amplitude(nominal)
    if literal_disturbance and sc.has_disturbance:
        amp = 1.0
    elements = scenario_elements(sc, entry, nominal) + tuple(elements)
    return (entry, sc, ctrl, sc.true_params(nominal), np.asarray(sc.x0, float), elements,
            SineDisturbance(amplitude=amp, omega=sc.omega),
            sc.t_final if t_final is None else t_final)


def _stored_lanes(cfg: dict):
    """The path a stored run took: its lane width (1: scalar), where this machine runs it
    (the same path reproduces the row bit for bit); else the automatic choice."""
    from .simulation.lanes import lane_support

    w = cfg.get("lanes")
    return w if w is None or lane_support().runs(w) else None


def simulate_from_config(cfg: dict, *, progress: bool = False) -> SimulationResult:
    """Re-run a simulation from the ``config`` a result saved (``result.config``)."""
    if not isinstance(cfg, dict):
        raise ConfigError(f"config: expected a JSON object, got {type(cfg).__name__}")
    try:
        plant = kind_class(cfg["plant"]["kind"], "plant").from_dict(cfg["plant"])
        ctrl = None
        if cfg.get("controller") is not None:
            c = dict(cfg["controller"])
            nominal = kind_class(c["nominal_plant"]["kind"], "plant").from_dict(
                c.pop("nominal_plant"))
            ctrl = controller_from_dict(c, nominal)
        elements = tuple(kind_class(e["kind"], "element").from_dict(e) for e in cfg["elements"])
        dist = kind_class(cfg["disturbance"]["kind"], "disturbance").from_dict(cfg["disturbance"])
        sens = cfg.get("sensor")
        sensor = None if sens is None else kind_class(sens["kind"], "sensor").from_dict(sens)
        observers = tuple(kind_class(o["kind"], "observer").from_dict(o) for o in cfg["observers"])
        labels = {k: cfg[k] for k in ("scenario", "plant_name") if k in cfg}
        table = simulate(plant, ctrl, np.asarray(cfg["x0"], float), elements=elements,
                         sensor=sensor, disturbance=dist, observers=observers, t_final=cfg["t_final"],
                         dt=cfg["dt"], save_every=cfg["save_every"], seeds=cfg.get("seed"),
                         lanes=_stored_lanes(cfg),
                         labels=labels, progress=progress)
    except KeyError as exc:
        raise ConfigError(f"config: missing field {exc.args[0]!r}") from None
    except (TypeError, AttributeError) as exc:
        raise ConfigError(f"config: malformed ({exc})") from None
    res = table.run(0)
    res.config.update({k: cfg[k] for k in ("scenario", "plant_name", "controller_name")
                       if k in cfg})
    return res
