"""Registries of the parts a user can name: plants (with their parameter sets and scenarios),
controllers, loop elements and observers.

A part registers itself in its own module (``register_plant(...)`` and so on); the built-in
parts are the modules of the packages ``underact.plants``, ``underact.controllers``,
``underact.elements`` and ``underact.observers``, discovered on first use. Adding a built-in
part is a new file in one of them; a user's part (``examples/custom_plant.py``) calls the
same ``register_*`` functions. Nothing is looked up by a plant's name except through the
entry that plant registered.
"""

from __future__ import annotations

import importlib
import math
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError

__all__ = ["Scenario", "PlantEntry", "ControllerEntry", "register_plant", "register_controller",
           "register_params_type", "register_kind", "kind_class", "plant_entry",
           "controller_entry", "plant_names", "controller_names", "plant_for", "plant_params",
           "random_plants", "random_factors"]




@dataclass(frozen=True)
class Scenario:
    """Initial state, true-plant perturbation and disturbance of one experiment.

    ``perturbation`` multiplies the nominal parameters to give the simulated (true) plant;
    ``disturbance_rel`` is the disturbance amplitude in units of the nominal plant's
    ``disturbance_scale`` (m g l for a pendulum), ``disturbance_abs`` an absolute one.
    """

    name: str
    description: str
    x0: tuple
    t_final: float = 10.0  # s
    perturbation: tuple = ()  # ((field, factor), ...)
    disturbance_rel: float = 0.0
    disturbance_abs: float | None = None
    omega: float = 2.0  # rad/s
    # start outside the normal form's domain: an energy swing-up with a catch is in charge
    # until the balancing controller takes over (underact.elements.swing_up)
    swing_up: bool = False

    def true_params(self, nominal):
        """The simulated (true) plant parameters: the nominal ones times the scenario's factors."""
        return nominal.perturbed(**dict(self.perturbation)) if self.perturbation else nominal

    def disturbance_amplitude(self, nominal) -> float:
        """Amplitude of F_d: ``disturbance_abs`` if set, else ``disturbance_rel`` times the
        nominal parameters' ``disturbance_scale`` (N m for the built-in plants); 0 for none."""
        if self.disturbance_abs is not None:
            return float(self.disturbance_abs)
        return float(self.disturbance_rel * nominal.disturbance_scale) if self.disturbance_rel \
            else 0.0

    @property
    def has_disturbance(self) -> bool:
        """Whether the scenario has a disturbance (a nonzero relative or absolute amplitude)."""
        return bool(self.disturbance_rel or self.disturbance_abs)


@dataclass(frozen=True)
class PlantEntry:
    """A named parameter set of a plant type, with its scenarios and design data.

    ``make(damping, **options)`` returns the nominal parameters. ``tuned_poles``,
    ``tuned_gamma`` and ``tuned_a_factor`` define the repaired finite-time design for this
    plant; ``designed_for`` says for which uncertainty set it was made and what it measured
    there (shown by ``underact list`` and the README). ``motor`` is the lab device's motor
    and amplifier (a :class:`~underact.elements.dc_motor.MotorParams`, None if unknown) and
    ``encoder_resolution`` its encoders' resolution for (q_a, q_u) in rad (or m) per
    count, None if unknown: the hardware models of a realistic loop. ``rig_spread`` and
    ``track_limit``: what the rig loop (:mod:`underact.loops`) draws per run and where the
    actuated coordinate's travel ends.
    """

    name: str
    description: str
    plant_class: type
    make: Callable
    scenarios: dict
    reproduce_scenarios: tuple
    tuned_poles: tuple
    tuned_gamma: float
    options: tuple = ()  # names of extra keyword options of make (e.g. "model")
    rbf_input_scale: tuple = (1.0, 10.0, 1.0, 10.0)
    tuned_a_factor: float = 1.0
    tuned_a_estimator: float = 0.0
    designed_for: dict = field(default_factory=dict)
    # the earlier default, tuned on the nominal plant alone (preset "tuned-nominal"); None
    # where the plant never had one
    nominal_tuned_poles: tuple | None = None
    nominal_tuned_gamma: float | None = None
    source: str = ""
    extra: dict = field(default_factory=dict)
    motor: object = None
    encoder_resolution: tuple | None = None
    # the `hardware` preset: the tuned design with these linear-analog poles, chosen under
    # the realistic loop (examples/hardware_sweep.py); None where none was chosen
    hardware_poles: tuple | None = None
    # what differs between two units of the lab plant (underact.loops.RigRange, each with
    # its source), drawn per run by the rig loop; and the end of travel of the actuated
    # coordinate (m or rad from the centre), a failure on the rig; None where there is none
    rig_spread: tuple = ()
    track_limit: float | None = None

    def params(self, *, damping: bool = False, **options):
        """The nominal parameters (``make(damping, **options)``), with viscous damping if
        ``damping``; an option the plant does not have is a ConfigError."""
        for k in options:
            if k not in self.options:
                raise ConfigError(f"{k}: plant {self.name!r} has no option {k!r}"
                                  + (f"; its options: {', '.join(self.options)}"
                                     if self.options else ""))
        return self.make(damping, **options)

    def plant(self, *, damping: bool = False, **options):
        """The nominal plant: ``plant_class`` on :meth:`params`."""
        return self.plant_class(self.params(damping=damping, **options))

    def scenario(self, name: str) -> Scenario:
        """The named scenario; an unknown name is a ConfigError listing the plant's."""
        try:
            return self.scenarios[name]
        except KeyError:
            raise ConfigError(f"scenario: unknown scenario {name!r} for plant {self.name!r}; "
                              f"choose one of {', '.join(self.scenarios)}") from None


@dataclass(frozen=True)
class ControllerEntry:
    """A controller by name: ``build(entry, nominal_plant) -> controller``; ``compare``:
    whether ``underact compare`` runs it by default."""

    name: str
    description: str
    build: Callable
    compare: bool = True


_KINDS: dict[str, type] = {}
_PLANTS: dict[str, PlantEntry] = {}
_CONTROLLERS: dict[str, ControllerEntry] = {}
_PARAMS_TYPES: dict[type, type] = {}
_LOADED = [False]
_BUILTIN_PACKAGES = ("underact.plants", "underact.controllers", "underact.elements",
                     "underact.observers", "underact.disturbances", "underact.sensors")


def _load_builtins() -> None:
    if _LOADED[0]:
        return
    _LOADED[0] = True
    for pkg_name in _BUILTIN_PACKAGES:
        pkg = importlib.import_module(pkg_name)
        for info in pkgutil.iter_modules(pkg.__path__):
            if not info.name.startswith("_"):
                importlib.import_module(f"{pkg_name}.{info.name}")


def register_plant(entry: PlantEntry, *, replace: bool = False) -> PlantEntry:
    """Add a named plant; a second entry with the same name is an error unless ``replace``."""
    if entry.name in _PLANTS and not replace and _PLANTS[entry.name] is not entry:
        raise ConfigError(f"plant: {entry.name!r} is registered already")
    _PLANTS[entry.name] = entry
    return entry


def register_params_type(params_cls: type, plant_cls: type) -> None:
    """Say which plant class simulates parameters of ``params_cls``."""
    _PARAMS_TYPES[params_cls] = plant_cls


def register_controller(entry: ControllerEntry, *, replace: bool = False) -> ControllerEntry:
    """Add a named controller; a second entry with the same name is an error unless
    ``replace``."""
    if entry.name in _CONTROLLERS and not replace and _CONTROLLERS[entry.name] is not entry:
        raise ConfigError(f"controller: {entry.name!r} is registered already")
    _CONTROLLERS[entry.name] = entry
    return entry


def register_kind(cls: type, *, replace: bool = False) -> type:
    """Class decorator: a part type whose ``to_dict()`` carries ``"kind": cls.kind`` and that
    ``cls.from_dict(d, nominal)`` rebuilds (saved configurations, design files). A second
    class of the same kind is an error unless ``replace`` (a user's system built again)."""
    kind = cls.kind
    if kind in _KINDS and _KINDS[kind] is not cls and not replace:
        raise ConfigError(f"kind: {kind!r} is registered already by {_KINDS[kind].__name__}")
    _KINDS[kind] = cls
    return cls


def kind_class(kind: str, what: str = "part") -> type:
    """The class registered for ``kind`` (:func:`register_kind`), the built-in parts loaded
    first; an unknown kind is a ConfigError naming ``what`` and the known kinds."""
    _load_builtins()
    try:
        return _KINDS[kind]
    except KeyError:
        raise ConfigError(f"{what} kind: unknown {kind!r}; known: {', '.join(sorted(_KINDS))}") \
            from None


def plant_names() -> tuple[str, ...]:
    """The registered plants' names, in registration order."""
    _load_builtins()
    return tuple(_PLANTS)


def controller_names() -> tuple[str, ...]:
    """The registered controllers' names, in registration order."""
    _load_builtins()
    return tuple(_CONTROLLERS)


def plant_entry(name: str) -> PlantEntry:
    """The registered plant ``name``; an unknown name is a ConfigError listing the known."""
    _load_builtins()
    try:
        return _PLANTS[name]
    except KeyError:
        raise ConfigError(f"plant: unknown plant {name!r}; choose one of "
                          f"{', '.join(_PLANTS)}") from None


def controller_entry(name: str) -> ControllerEntry:
    """The registered controller ``name``; an unknown name is a ConfigError listing the
    known."""
    _load_builtins()
    try:
        return _CONTROLLERS[name]
    except KeyError:
        raise ConfigError(f"controller: unknown controller {name!r}; choose one of "
                          f"{', '.join(_CONTROLLERS)} or a .toml design file") from None


def plant_params(name: str, *, damping: bool = False, **options):
    """The nominal parameters of a named plant."""
    return plant_entry(name).params(damping=damping, **options)


def plant_for(obj):
    """A plant object for ``obj``: a plant (returned as is) or a parameter dataclass."""
    if hasattr(type(obj), "hooks") and hasattr(obj, "dynamics"):
        return obj
    _load_builtins()
    cls = _PARAMS_TYPES.get(type(obj))
    if cls is None:
        raise ConfigError(f"plant: expected a plant or plant parameters, got "
                          f"{type(obj).__name__}")
    return cls(obj)


DISTRIBUTIONS = ("uniform", "normal")


def draw_factors(fields: tuple[str, ...], run_ids, *, level: float, seed: int,
                 distribution: str = "uniform", n_total: int | None = None) -> np.ndarray:
    """Factors (len(run_ids), len(fields)) of the given runs at uncertainty ``level``.

    Run i uses its own stream ``SeedSequence(seed).spawn(n_total)[i]``, so its draw depends
    on neither the batch nor the chunk it is run in. ``uniform``: each factor uniform in
    [1 - level, 1 + level]; ``normal``: 1 + level Z, Z standard normal. Either way the
    underlying random numbers are the same at every level (common random numbers). A factor
    <= 0 is an error, never clipped.
    """
    if distribution not in DISTRIBUTIONS:
        raise ConfigError(f"distribution: must be one of {', '.join(DISTRIBUTIONS)}, got "
                          f"{distribution!r}")
    run_ids = np.asarray(run_ids, dtype=np.int64)
    n_total = int(run_ids.max()) + 1 if n_total is None else int(n_total)
    children = np.random.SeedSequence(seed).spawn(n_total)
    out = np.empty((run_ids.size, len(fields)))
    for j, i in enumerate(run_ids):
        rng = np.random.default_rng(children[int(i)])
        if distribution == "uniform":
            out[j] = rng.uniform(1 - level, 1 + level, size=len(fields))
        else:
            out[j] = 1.0 + level * rng.standard_normal(len(fields))
    if np.any(out <= 0):
        raise ConfigError(f"uncertainty: a {distribution} factor of {level:g} drew a parameter "
                          f"<= 0 (factor {out.min():.3g}); use a smaller --uncertainty")
    return out


def random_factors(fields: tuple[str, ...], n: int, *, spread: float, seed: int) -> list[dict]:
    """n dicts of factors uniform in [1 - spread, 1 + spread], run i from its own stream
    ``SeedSequence(seed).spawn(n)[i]`` (so a run's draw does not depend on the batch size)."""
    if not (isinstance(spread, (int, float)) and math.isfinite(spread) and 0 <= spread < 1):
        raise ConfigError(f"spread: must lie in [0, 1), got {spread!r}")
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"n: must be an integer >= 1, got {n!r}")
    f = draw_factors(tuple(fields), range(int(n)), level=spread, seed=seed, n_total=int(n))
    return [dict(zip(fields, row.tolist(), strict=True)) for row in f]


def random_plants(nominal, n: int, *, spread: float = 0.2, seed: int = 0,
                  fields: tuple[str, ...] | None = None) -> list:
    """n perturbed copies of ``nominal`` (parameters): each field in ``fields`` (default: the
    plant type's ``uncertain_fields``) times an independent factor uniform in
    [1 - spread, 1 + spread]; run i draws from its own stream ``SeedSequence(seed).spawn(n)[i]``,
    so a run's plant does not depend on the batch size."""
    if fields is None:
        fields = plant_for(nominal).uncertain_fields
    return [nominal.perturbed(**f) for f in random_factors(tuple(fields), n, spread=spread,
                                                           seed=seed)]
