"""The loop a study runs in: ``ideal`` or ``rig``.

``ideal``: the paper's setting. The true plant is the study's plant (the nominal one, or a
draw), the controller reads its exact continuous state, and its output reaches the plant
unlimited. Success is ``settled``: every position within 1e-3 (rad or m) for a second.

``rig``: the lab rig's realistic loop, from the plant entry's motor and encoders.

- the true plant is the rigid-body model (where the plant has one) with viscous damping,
  the study's mechanical factors applied to it, then the rig's own spread (below);
- sensors (:class:`~underact.sensors.lab.LabSensors`): encoders of the entry's resolution
  sampled at ``rate``, velocities by Quanser's filter A s/(s + A), A = 50 1/s (actuated)
  and 100 1/s (unactuated) by Tustin, optional Gaussian noise (each run its own seed);
- the controller's output held at ``rate`` (optionally one sample late), then the DC motor
  and its amplifier, +-v_max: the controller is never given more than the amplifier gives;
- the entry's track limit, where it has one, ends a run as a failure;
- success is ``balanced`` (:class:`~underact.observers.rig.Balanced`): the run reached its
  horizon and the pendulum stayed within 0.05 rad of upright over the last second.

**The rig's spread.** Two units of the same lab plant differ in more than their masses and
lengths. With ``spread`` on, each run also draws, from its own stream (the second child of
its factor stream: the same for every controller and uncertainty level), every range of
the entry's ``rig_spread`` (:class:`RigRange`): the motor's resistance and torque
constant, the viscous damping, and any parameter whose nominal value is in doubt. Each
range carries its source, shown by ``underact list --loop rig``.

A loop is a value: ``ideal_loop()`` or ``rig_loop(...)``, or :func:`make_loop` from a name
(the CLI's ``--loop``); ``to_dict()`` is what a stored study records.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError

__all__ = ["LOOP_NAMES", "RigRange", "MOTOR_SPREAD", "LoopRuns", "IdealLoop", "RigLoop", "make_loop",
           "loop_from_dict", "rig_streams"]

LOOP_NAMES = ("ideal", "rig")
LAWS = ("uniform", "log-uniform")
MODES = ("factor", "value")
PARTS = ("plant", "motor")


@dataclass(frozen=True)
class RigRange:
    """One parameter that differs between two units of a lab plant.

    ``part``: ``"plant"`` (a field of the plant's parameters) or ``"motor"`` (a field of its
    :class:`~underact.elements.dc_motor.MotorParams`; ``kt`` also sets ``km``, the same
    constant in SI units). ``mode``: ``"factor"`` multiplies the nominal value, ``"value"``
    replaces it. ``law``: ``"uniform"`` or ``"log-uniform"`` on [low, high]. ``source``:
    where the range comes from.
    """

    part: str
    field: str
    low: float
    high: float
    mode: str = "factor"
    law: str = "uniform"
    source: str = ""

    def __post_init__(self) -> None:
        for name, v, allowed in (("part", self.part, PARTS), ("mode", self.mode, MODES),
                                 ("law", self.law, LAWS)):
            if v not in allowed:
                raise ConfigError(f"rig range {self.field}: {name} must be one of "
                                  f"{', '.join(allowed)}, got {v!r}")
        for name in ("low", "high"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"rig range {self.field}: {name} must be finite and > 0, "
                                  f"got {v!r}")
        if self.low > self.high:
            raise ConfigError(f"rig range {self.field}: low {self.low!r} > high {self.high!r}")

    def draw(self, unit: float) -> float:
        """The range's value at ``unit`` in [0, 1): uniform or log-uniform on [low, high]."""
        if self.law == "uniform":
            return self.low + (self.high - self.low) * unit
        return math.exp(math.log(self.low) + (math.log(self.high) - math.log(self.low)) * unit)

    def describe(self) -> str:
        """One line: what is drawn, how, and the source."""
        what = f"{self.part} {self.field}"
        how = "x" if self.mode == "factor" else "="
        return (f"{what} {how} {self.law} [{self.low:.3g}, {self.high:.3g}]"
                + (f" ({self.source})" if self.source else ""))

    def to_dict(self) -> dict:
        """Every field by name."""
        return dataclasses.asdict(self)


# what differs between two units of any motor-driven lab plant (the DC motor's part of each
# plant's rig_spread)
MOTOR_SPREAD = (
    RigRange("motor", "Rm", 0.9, 1.25, source="a +-10 % winding tolerance, and copper's "
             "+0.39 %/K for a winding up to 40 K above 20 C: an engineering estimate, no "
             "unit's spread is published"),
    RigRange("motor", "kt", 0.9, 1.1, source="+-10 % on the torque and back-EMF constant "
             "(one constant in SI units): an engineering estimate"),
)


def rig_streams(seed: int, run_ids, n_total: int, k: int) -> np.ndarray:
    """(len(run_ids), k) numbers uniform in [0, 1) and (len(run_ids),) sensor seeds: run i's
    from the second child of its stream ``SeedSequence(seed).spawn(n_total)[i]`` (the first
    is its random initial state and disturbance), so every controller and level sees the
    same rig. Returned as one array (k columns, then the seed column)."""
    run_ids = np.asarray(run_ids, dtype=np.int64)
    children = np.random.SeedSequence(seed).spawn(int(n_total))
    out = np.empty((run_ids.size, k + 1))
    for j, i in enumerate(run_ids):
        rng = np.random.default_rng(children[int(i)].spawn(2)[1])
        out[j, :k] = rng.random(k)
        out[j, k] = float(rng.integers(0, 2**52))  # exact in the sensor's float64 parameters
    return out


@dataclass(frozen=True)
class LoopRuns:
    """What a batch of runs needs from its loop: the true plants, a sensor per run (None
    for the exact state), the elements per run, the observers, and each run's rig draw
    (a dict of the drawn values, empty in the ideal loop)."""

    plants: list
    sensors: list | None
    elements: list
    observers: tuple | None
    draws: list


class _LoopBase:
    name = ""
    success = ""

    def describe(self) -> str:  # pragma: no cover - overridden
        raise NotImplementedError


@dataclass(frozen=True)
class IdealLoop(_LoopBase):
    """Exact continuous state, unlimited input; success ``settled``."""

    name = "ideal"
    success = "settled"

    def runs(self, entry, nominal, factors, run_ids, *, seed: int, n_total: int,
             scenario=None, t_final: float, dt: float = 1e-4,
             early_exit: bool = False) -> LoopRuns:
        """The runs of a study: ``factors`` one dict of mechanical factors per run (the
        other arguments are the rig's; the ideal loop draws nothing, and its early exit is
        the simulation's ``stop_on_settle``)."""
        from .elements.swing_up import scenario_elements

        plants = [nominal.perturbed(**f) if f else nominal for f in factors]
        elems = scenario_elements(scenario, entry, nominal) if scenario is not None else ()
        return LoopRuns(plants, None, [tuple(elems)] * len(plants), None,
                        [{} for _ in plants])

    def describe(self) -> str:
        """One line: what the loop is and its success."""
        return "ideal loop: exact state, unlimited input; success = settled (|q| < 1e-3)"

    def to_dict(self) -> dict:
        """``{"name": "ideal"}``."""
        return {"name": self.name}


@dataclass(frozen=True)
class RigLoop(_LoopBase):
    """The lab rig's realistic loop (the module docstring); success ``balanced``."""

    rate: float = 500.0  # Hz
    delay: int = 0  # samples
    noise_std: tuple = (0.0, 0.0)  # (actuated, unactuated), rad or m
    velocity_bandwidth: tuple = (50.0, 100.0)  # 1/s
    spread: bool = True  # the entry's rig_spread drawn per run
    balance_tol: float = 0.05  # rad
    velocity_noise_std: tuple = (0.0, 0.0)  # on the velocity estimates (rad/s or m/s)
    name = "rig"
    success = "balanced"

    def __post_init__(self) -> None:
        if not (isinstance(self.rate, (int, float)) and math.isfinite(self.rate)
                and self.rate > 0):
            raise ConfigError(f"--rate: must be finite and > 0 (Hz), got {self.rate!r}")
        if self.delay not in (0, 1):
            raise ConfigError(f"--delay: must be 0 or 1 sample, got {self.delay!r}")
        for name in ("noise_std", "velocity_bandwidth", "velocity_noise_std"):
            v = tuple(getattr(self, name))
            if len(v) != 2 or not all(isinstance(a, (int, float)) and math.isfinite(a)
                                      and a >= 0 for a in v):
                raise ConfigError(f"{name}: give two finite values >= 0, got {v!r}")
            object.__setattr__(self, name, tuple(float(a) for a in v))

    @staticmethod
    def has_rig(entry) -> bool:
        """Whether the plant entry has what a rig needs: a motor and encoders."""
        return entry.motor is not None and entry.encoder_resolution is not None

    @property
    def exit_band(self) -> float:
        """The early exit's band (rad): EXIT_BAND, a fifth of the tolerance, scaled with
        ``balance_tol``."""
        from .observers.rig import BALANCE_TOL, EXIT_BAND

        return EXIT_BAND * self.balance_tol / BALANCE_TOL

    def check_entry(self, entry) -> None:
        """A ConfigError where the plant entry lacks what a rig needs (motor, encoders)."""
        if not self.has_rig(entry):
            raise ConfigError(f"--loop rig: plant {entry.name!r} names no motor or encoders "
                              f"in its registry entry; run it in --loop ideal")

    def steps(self, dt: float) -> int:
        """The sample period in integration steps ``dt``, a ConfigError unless whole."""
        from .parts import sample_steps

        return sample_steps(1.0 / self.rate, dt, f"--rate: the sample period 1/{self.rate:g} s")

    def period(self, dt: float) -> float:
        """The sample period (s), a ConfigError unless it is a whole number of steps ``dt``."""
        self.steps(dt)
        return 1.0 / self.rate

    def true_nominal(self, entry):
        """The rig's nominal true plant: rigid-body model (where there is one), damped."""
        kw = {"model": "rigid"} if "model" in entry.options else {}
        return entry.params(damping=True, **kw)

    def sensor(self, entry, dt: float, seed: int):
        """The encoders and velocity filters, with noise from ``seed``."""
        from .sensors.lab import LabSensors

        return LabSensors(period=self.period(dt), resolution=tuple(entry.encoder_resolution),
                          velocity_bandwidth=self.velocity_bandwidth,
                          noise_std=self.noise_std, seed=int(seed),
                          velocity_noise_std=self.velocity_noise_std)

    def hold(self, dt: float):
        """The zero-order hold at the sample rate."""
        from .elements.zero_order_hold import ZeroOrderHold

        return ZeroOrderHold(self.period(dt), delay=self.delay)

    def chain(self, entry, dt: float, motor=None, *, before: tuple = (),
              between: tuple = ()) -> tuple:
        """The elements after the controller: ``before`` (a scenario's own, e.g. the
        swing-up), the hold, ``between`` (e.g. an actuator's lag on the held command), then
        the DC motor: ``motor`` (the true one; default the entry's), driven through the
        entry's datasheet motor."""
        from .elements.dc_motor import DCMotor

        return (*before, self.hold(dt), *between,
                DCMotor(entry.motor if motor is None else motor, nominal=entry.motor))

    def observers(self, entry, *, early_exit: bool = False) -> tuple:
        """The standard metrics, ``balanced``, and the entry's track limit where it has one.
        ``balanced`` is judged over the run's last second; with ``early_exit`` a run whose
        pendulum stays within EXIT_BAND (a fifth of the tolerance) for EXIT_HOLD seconds
        stops there, balanced (``Balanced``)."""
        from .observers.rig import EXIT_HOLD, Balanced, TrackLimit
        from .observers.standard import default_observers

        obs = default_observers(stop_on_settle=False) + (
            Balanced(tol=self.balance_tol, exit_band=self.exit_band if early_exit else 0.0,
                     exit_hold=EXIT_HOLD),)
        if entry.track_limit is not None:
            obs += (TrackLimit(float(entry.track_limit), index=0),)
        return obs

    def draw(self, entry, true_plant, unit_row) -> tuple:
        """(true plant, true motor, drawn values) of one run from its numbers in [0, 1)."""
        motor = entry.motor
        plant_f, plant_v, motor_f, drawn = {}, {}, {}, {}
        for r, u in zip(entry.rig_spread if self.spread else (), unit_row, strict=False):
            v = r.draw(float(u))
            drawn[f"rig_{r.part}_{r.field}"] = v
            if r.part == "plant" and r.mode == "value":
                plant_v[r.field] = v
            elif r.part == "plant":
                plant_f[r.field] = plant_f.get(r.field, 1.0) * v
            else:  # a motor value as a factor on the nominal motor
                f = v if r.mode == "factor" else v / getattr(motor, r.field)
                motor_f[r.field] = motor_f.get(r.field, 1.0) * f
        p = true_plant.perturbed(**plant_f) if plant_f else true_plant
        if plant_v:
            p = dataclasses.replace(p, **plant_v)
        if "kt" in motor_f:  # one constant in SI units: torque per amp = volts per rad/s
            motor_f["km"] = motor_f["kt"]
        return p, (motor.perturbed(**motor_f) if motor_f else motor), drawn

    def runs(self, entry, nominal, factors, run_ids, *, seed: int, n_total: int,
             scenario=None, t_final: float, dt: float = 1e-4,
             early_exit: bool = False) -> LoopRuns:
        """The runs of a study: ``factors`` one dict of mechanical factors per run, applied
        to the rig's nominal true plant; then each run's rig draw. ``early_exit``: the
        observers' (:meth:`observers`)."""
        from .elements.swing_up import scenario_elements

        self.check_entry(entry)
        base = self.true_nominal(entry)
        k = len(entry.rig_spread)
        units = rig_streams(seed, run_ids, n_total, k)
        own = tuple(scenario_elements(scenario, entry, nominal)) if scenario is not None else ()
        plants, sensors, elements, draws = [], [], [], []
        for f, row in zip(factors, units, strict=True):
            p, motor, drawn = self.draw(entry, base.perturbed(**f) if f else base, row[:k])
            plants.append(p)
            sensors.append(self.sensor(entry, dt, int(row[k])))
            elements.append(self.chain(entry, dt, motor, before=own))
            draws.append(drawn)
        return LoopRuns(plants, sensors, elements,
                        self.observers(entry, early_exit=early_exit), draws)

    def describe(self) -> str:
        """One line: what the loop is and its success."""
        noise = "" if not any(self.noise_std) else f", noise {self.noise_std}"
        return (f"rig loop: encoders at {self.rate:g} Hz{noise}, Quanser's velocity filters, "
                f"zero-order hold{' one sample late' if self.delay else ''}, DC motor and "
                f"amplifier, damping{', the rig spread' if self.spread else ''}; success = "
                f"balanced (|q_u| < {self.balance_tol:g} rad over the last second)")

    def to_dict(self) -> dict:
        """The loop's name and every option."""
        return {"name": self.name, "rate": self.rate, "delay": self.delay,
                "noise_std": list(self.noise_std),
                "velocity_bandwidth": list(self.velocity_bandwidth), "spread": self.spread,
                "balance_tol": self.balance_tol,
                "velocity_noise_std": list(self.velocity_noise_std)}


def make_loop(name: str, **options):
    """The loop called ``name`` (``ideal`` or ``rig``) with the rig's ``options``."""
    if name == "ideal":
        if options:
            raise ConfigError(f"--loop ideal: takes no options, got {', '.join(options)}")
        return IdealLoop()
    if name == "rig":
        return RigLoop(**options)
    raise ConfigError(f"--loop: must be one of {', '.join(LOOP_NAMES)}, got {name!r}")


def loop_from_dict(d: dict | None):
    """The loop of :meth:`to_dict` (None: the ideal loop, a study from before loops)."""
    if d is None:
        return IdealLoop()
    d = dict(d)
    name = d.pop("name")
    if name == "rig":
        d["noise_std"] = tuple(d.get("noise_std", (0.0, 0.0)))
        d["velocity_bandwidth"] = tuple(d.get("velocity_bandwidth", (50.0, 100.0)))
        d["velocity_noise_std"] = tuple(d.get("velocity_noise_std", (0.0, 0.0)))
    return make_loop(name, **d)
