"""The robustness suite: each criterion at many levels, a score per criterion and overall.

The idea of the DFKI double-pendulum benchmark's robustness test (``leaderboard/*/
robustness_v2``), on our plants, seeded and with every run stored. A *criterion* is one
entry of :data:`CRITERIA`: a name, its levels, its repetitions, and a function that makes
one run's setup (plant, initial state, disturbance, loop elements) from a level and a random
generator. The built-in criteria:

- ``param:<field>``, one per uncertain parameter of the plant type: that parameter alone
  times each of 21 factors over 0.75-1.25, every other parameter nominal;
- ``initial-angle``: the unactuated angle's initial value at 21 levels from 0 to 0.9 pi/2
  (0 to 81 degrees, inside the normal form's domain), the other coordinates at rest;
- ``pulses``: three Gaussian pulses on the unactuated coordinate per run, widths (standard
  deviations) uniform in 0.05-0.1 s, centres uniform in [1 s, t_final - 4 s], random signs,
  peak amplitude at 21 levels from 0 to ``pulse_max`` times m g l (the plant's
  disturbance scale); ``repetitions`` draws per level;
- ``noise``: Gaussian noise on both position readings (true velocities, read at every
  step), std from 0 to ``noise_max`` (0.01 rad), ``repetitions`` seeds per level;
- ``delay``: the controller sampled at period T and applied one sample late
  (``ZeroOrderHold(T, delay=1)``), T from one step to ``delay_max`` (20 ms);
- ``actuator``: a first-order torque response u' = (u_cmd - u)/tau (``FirstOrderLag``),
  tau up to ``lag_max`` (50 ms);
- the DFKI benchmark's criteria (``robustness_v2``) the others lack: ``velocity-noise``
  (Gaussian noise on both velocity estimates, std 0 to 0.5 rad/s), ``torque-noise``
  (Gaussian noise on the torque drawn every 2 ms and held, std 0 to 1 m g l; the
  benchmark's 1.1 N m is about its pendulum's m g l) and ``torque-response``
  (tau_k = tau_{k-1} + k (tau_des - tau_{k-1}) every 2 ms, k from 0.1 to 2:
  :class:`~underact.elements.torque_response.TorqueResponse`), and its damping
  variation: ``damping:<field>``, each viscous damping of the plant alone (the fields the
  entry's ``damping`` option sets: Dr and Dp of the rotary pendulums, B_eq and B_p of the
  cart-pole) at 21 levels from 0 to twice the most any source gives
  (:func:`damping_ranges`; none where no value is known, as for the inertia wheel). Its
  Coulomb friction variation is not here: the plant models have no Coulomb term, and no
  source gives these units' Coulomb friction.

Every run starts from the scenario's initial state on the *nominal* plant (the scenario's
own perturbation and disturbance are not used), the controller built on the nominal plant,
the horizon 15 s.

**Success** is the same for every controller, and each criterion says which: the
parameters, the initial angle and the pulses ask that the run *settled* (every position
coordinate within 1e-3 of zero from its settling time to the end of the run, for at least
1 s) within the horizon, with no divergence. Noise (on positions, velocities or the
torque), delay and the actuators (lag, step response) leave every controller a residual
motion of the order of the noise, so for them success is
*balanced*: the run reached the horizon and the pendulum stayed within 0.05 rad of upright
over its last second (the final-state tolerance by which the DFKI benchmark judges its
noise and delay criteria, for the same reason); each row reports beside it the residual
(``balance_residual_<state>``) and the effort (``control_energy``). Pulse runs run to the
horizon, so a run settled before a pulse and knocked out by it counts as not settled. A
criterion's score is its fraction of successful runs; the overall score is the mean of the
criteria's.

With ``loop`` a :class:`~underact.loops.RigLoop` (``robustness --loop rig``) every run is
in the rig's loop on its nominal unit (the damped rigid plant, encoders, filters, the held
output, the DC motor and its amplifier; no spread: each criterion moves one thing), and
success is *balanced* for every criterion. There the noise criterion adds Gaussian noise
to the encoder readings, the delay criterion samples the whole loop (sensors and hold) at
period T from the rig's own up to ``delay_max`` with one sample of delay, and the
actuator's lag sits between the held command and the motor.

A criterion of your own is one call: ``register_criterion(name, factory)``, where
``factory(ctx)`` returns a :class:`Criterion` (or a list of them) for a
:class:`SuiteContext`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .._version import __version__
from ..controllers.files import make_controller
from ..disturbances.pulses import GaussianPulses
from ..elements.swing_up import has_swing_up, swing_up_elements
from ..errors import ConfigError
from ..normal_forms.shape_variable import DOMAIN_LIMIT
from ..observers.rig import balance_residual_column
from ..registry import plant_entry, plant_for, plant_names
from ..simulation.simulate import simulate
from .stats import wilson_interval

__all__ = ["SuiteContext", "RunSetup", "Criterion", "CRITERIA", "register_criterion",
           "criterion_names", "build_criteria", "run_suite", "SuiteResult", "plot_suite",
           "SUCCESS", "SUCCESS_RIG", "damping_ranges"]

SUCCESS = ("parameters, damping, initial angle, pulses: settled (every position within 1e-3 "
           "of zero from the settling time to the end of the run, for at least 1 s, within the "
           "horizon, without divergence); noise, delay, actuator, velocity-noise, "
           "torque-noise, torque-response: balanced (the pendulum within 0.05 rad of "
           "upright over the last second of the horizon)")
SUCCESS_RIG = ("balanced: the run reached the horizon without diverging and the pendulum "
               "stayed within 0.05 rad of upright over its last second (every criterion)")


@dataclass(frozen=True)
class SuiteContext:
    """What a criterion may know: the plant entry's nominal parameters and model, the base
    initial state, the horizon and the suite's options."""

    plant: str
    nominal: object
    model: object
    x0: tuple
    t_final: float
    n_levels: int = 21
    repetitions: int = 5
    pulse_max: float = 3.0
    noise_max: float = 0.01  # rad (or m): the noise criterion's largest std
    delay_max: float = 0.02  # s: the delay criterion's largest sample period
    lag_max: float = 0.05  # s: the actuator criterion's largest time constant
    velocity_noise_max: float = 0.5  # rad/s (m/s): the DFKI benchmark's largest
    torque_noise_max: float = 1.0  # m g l: the torque noise's largest std
    control_period: float = 0.002  # s: the DFKI benchmark's control step (torque criteria)
    dt: float = 1e-4
    loop: object = None  # None (ideal) or the RigLoop every run is in

    @property
    def unactuated(self) -> int:
        """Index of the unactuated angle in the state."""
        return self.model.normal_form().unactuated


@dataclass(frozen=True)
class RunSetup:
    """One run of a criterion: the true plant, the initial state, the disturbance (or None),
    the loop elements after the controller's output, the sensor (or None: the true state),
    and whether it may stop once settled."""

    plant: object
    x0: tuple
    disturbance: object = None
    elements: tuple = ()
    sensor: object = None
    stop_on_settle: bool = True
    loop: object = None  # on the rig: this run's own RigLoop (e.g. noisier), None: the suite's


@dataclass(frozen=True)
class Criterion:
    """A criterion: ``levels`` (values of ``level_label``), ``repetitions`` per level (1 for
    a deterministic one) and ``setup(level, rng) -> RunSetup``. Every run of a criterion
    must use the same part types (one compiled kernel)."""

    name: str
    description: str
    level_label: str
    levels: tuple
    repetitions: int
    setup: Callable = field(repr=False)
    success: str = "settled"  # the column that judges a run: "settled" or "balanced"


CRITERIA: dict[str, Callable] = {}


def register_criterion(name: str, factory: Callable) -> None:
    """Add a criterion: ``factory(ctx: SuiteContext)`` returns a Criterion or a list."""
    if name in CRITERIA:
        raise ConfigError(f"criterion: {name!r} is registered already")
    CRITERIA[name] = factory


def criterion_names() -> tuple[str, ...]:
    """The registered criteria, in registration order."""
    return tuple(CRITERIA)


# --- the built-in criteria ----------------------------------------------------------------------
def _parameter_criteria(ctx: SuiteContext) -> list[Criterion]:
    levels = tuple(np.linspace(0.75, 1.25, ctx.n_levels).tolist())
    out = []
    for f in ctx.model.uncertain_fields:
        def setup(level, rng, f=f):
            return RunSetup(plant=ctx.nominal.perturbed(**{f: level}), x0=ctx.x0)
        out.append(Criterion(f"param:{f}", f"{f} alone times a factor in 0.75-1.25",
                             f"factor on {f}", levels, 1, setup))
    return out


def damping_ranges(plant: str) -> dict[str, float]:
    """Each viscous damping field of a plant entry and the damping criterion's largest value:
    twice the most any source gives (the entry's damped nominal, the top of its rig range).
    The damping fields are those the entry's ``damping`` option sets; a plant with no known
    damping values has none."""
    entry = plant_entry(plant)
    try:
        damped = entry.params(damping=True)
    except (ValueError, ConfigError):
        return {}  # no damping values are known for this parameter set
    plain = entry.params()
    out = {}
    for f in (f.name for f in dataclasses.fields(damped)):
        v = getattr(damped, f)
        if v == getattr(plain, f):
            continue
        top = float(v)
        for r in entry.rig_spread:
            if r.part == "plant" and r.field == f:
                top = max(top, r.high if r.mode == "value" else r.high * float(v))
        out[f] = 2.0 * top
    return out


def _damping(ctx: SuiteContext) -> list[Criterion]:
    out = []
    for f, top in damping_ranges(ctx.plant).items():
        levels = tuple(np.linspace(0.0, top, ctx.n_levels).tolist())

        def setup(level, rng, f=f):
            return RunSetup(plant=dataclasses.replace(ctx.nominal, **{f: level}), x0=ctx.x0)
        out.append(Criterion(f"damping:{f}", f"the viscous damping {f} alone from 0 to "
                             f"{top:.3g} (twice the most a source gives)", f"{f} (SI)",
                             levels, 1, setup))
    return out


def _initial_angle(ctx: SuiteContext) -> Criterion:
    iu = ctx.unactuated
    name = ctx.model.state_names[iu]
    levels = tuple(np.linspace(0.0, 0.9 * DOMAIN_LIMIT, ctx.n_levels).tolist())

    def setup(level, rng):
        x0 = [0.0] * len(ctx.x0)
        x0[iu] = level
        return RunSetup(plant=ctx.nominal, x0=tuple(x0))
    return Criterion("initial-angle", f"{name}(0) from 0 to 0.9 pi/2, everything else at rest",
                     f"{name}(0) (rad)", levels, 1, setup)


def _pulses(ctx: SuiteContext) -> Criterion:
    scale = float(ctx.nominal.disturbance_scale)
    levels = tuple(np.linspace(0.0, ctx.pulse_max, ctx.n_levels).tolist())
    last = ctx.t_final / 2  # the second half of the run is left to recover
    if last < 1.0:
        raise ConfigError(f"t-final: the pulse criterion needs a horizon >= 2 s (pulses in "
                          f"[1 s, t_final / 2]), got {ctx.t_final:g}")

    def setup(level, rng):
        c = rng.uniform(1.0, last, size=3)
        s = rng.uniform(0.05, 0.1, size=3)
        sign = rng.choice([-1.0, 1.0], size=3)
        pulses = tuple((float(level * scale * g), float(ci), float(si))
                       for g, ci, si in zip(sign, c, s, strict=True))
        return RunSetup(plant=ctx.nominal, x0=ctx.x0, disturbance=GaussianPulses(pulses),
                        stop_on_settle=False)
    return Criterion("pulses", "3 Gaussian pulses on the pendulum, widths 0.05-0.1 s, random "
                     "signs and times", "pulse peak (m g l)", levels, ctx.repetitions, setup)


def _noise(ctx: SuiteContext) -> Criterion:
    """Gaussian noise on both position readings, sampled at every step (true velocities):
    the law's sensitivity to measurement noise alone."""
    from ..sensors.lab import LabSensors

    levels = tuple(np.linspace(0.0, ctx.noise_max, ctx.n_levels).tolist())
    dt = ctx.dt

    def setup(level, rng):
        if ctx.loop is not None:  # the rig: noise on its encoders' readings
            return RunSetup(plant=ctx.nominal, x0=ctx.x0, stop_on_settle=False,
                            loop=dataclasses.replace(ctx.loop, noise_std=(level, level)))
        s = LabSensors(period=dt, velocity_bandwidth=(0.0, 0.0), noise_std=(level, level),
                       seed=int(rng.integers(0, 2**53)))
        return RunSetup(plant=ctx.nominal, x0=ctx.x0, sensor=s, stop_on_settle=False)
    return Criterion("noise", "Gaussian noise on both position readings", "noise std (rad "
                     "or m)", levels, ctx.repetitions, setup, success="balanced")


def _delay(ctx: SuiteContext) -> Criterion:
    """A sampled controller with a one-sample computation delay: the output held for T and
    applied one period late (a lag of 1.5 T on average); T at 21 levels up to delay_max."""
    from ..elements.zero_order_hold import ZeroOrderHold

    first = 1 if ctx.loop is None else ctx.loop.steps(ctx.dt)
    steps = np.unique(np.rint(np.linspace(first, ctx.delay_max / ctx.dt, ctx.n_levels)))
    levels = tuple(float(k * ctx.dt) for k in steps)

    def setup(level, rng):
        if ctx.loop is not None:  # the rig: the whole loop sampled at T, one sample late
            return RunSetup(plant=ctx.nominal, x0=ctx.x0, stop_on_settle=False,
                            loop=dataclasses.replace(ctx.loop, rate=1.0 / level, delay=1))
        return RunSetup(plant=ctx.nominal, x0=ctx.x0, stop_on_settle=False,
                        elements=(ZeroOrderHold(level, delay=1),))
    return Criterion("delay", "sampled at period T, applied one sample late",
                     "sample period T (s)", levels, 1, setup, success="balanced")


def _actuator(ctx: SuiteContext) -> Criterion:
    """A first-order actuator response u' = (u_cmd - u) / tau, tau at 21 levels up to
    lag_max."""
    from ..elements.first_order_lag import FirstOrderLag

    levels = tuple(np.linspace(ctx.lag_max / ctx.n_levels, ctx.lag_max, ctx.n_levels).tolist())

    def setup(level, rng):
        return RunSetup(plant=ctx.nominal, x0=ctx.x0, elements=(FirstOrderLag(level),),
                        stop_on_settle=False)
    return Criterion("actuator", "first-order torque response u' = (u_cmd - u)/tau",
                     "tau (s)", levels, 1, setup, success="balanced")


def _velocity_noise(ctx: SuiteContext) -> Criterion:
    """Gaussian noise on both velocity estimates, std 0 to ``velocity_noise_max`` (the DFKI
    benchmark's 0 to 0.5), read every step in the ideal loop (true positions and
    velocities plus the noise), on the rig's filtered estimates on the rig."""
    from ..sensors.lab import LabSensors

    levels = tuple(np.linspace(0.0, ctx.velocity_noise_max, ctx.n_levels).tolist())

    def setup(level, rng):
        if ctx.loop is not None:
            return RunSetup(plant=ctx.nominal, x0=ctx.x0, stop_on_settle=False,
                            loop=dataclasses.replace(ctx.loop,
                                                     velocity_noise_std=(level, level)))
        s = LabSensors(period=ctx.dt, velocity_bandwidth=(0.0, 0.0),
                       velocity_noise_std=(level, level), seed=int(rng.integers(0, 2**53)))
        return RunSetup(plant=ctx.nominal, x0=ctx.x0, sensor=s, stop_on_settle=False)
    return Criterion("velocity-noise", "Gaussian noise on both velocity estimates",
                     "noise std (rad/s or m/s)", levels, ctx.repetitions, setup,
                     success="balanced")


def _torque_noise(ctx: SuiteContext) -> Criterion:
    """Gaussian noise on the torque, drawn every 2 ms (the DFKI benchmark's control step)
    and held, std 0 to ``torque_noise_max`` times m g l (the plant's disturbance scale;
    the benchmark's 1.1 N m is about its pendulum's m g l)."""
    from ..elements.torque_noise import TorqueNoise

    scale = float(ctx.nominal.disturbance_scale)
    levels = tuple(np.linspace(0.0, ctx.torque_noise_max, ctx.n_levels).tolist())

    def setup(level, rng):
        return RunSetup(plant=ctx.nominal, x0=ctx.x0, stop_on_settle=False,
                        elements=(TorqueNoise(ctx.control_period, level * scale,
                                              seed=int(rng.integers(0, 2**53))),))
    return Criterion("torque-noise", "Gaussian noise on the torque, held over 2 ms",
                     "noise std (m g l)", levels, ctx.repetitions, setup, success="balanced")


def _torque_response(ctx: SuiteContext) -> Criterion:
    """The DFKI benchmark's torque step response tau_k = tau_{k-1} + k (tau_des -
    tau_{k-1}) every 2 ms, k from 0.1 to 2."""
    from ..elements.torque_response import TorqueResponse

    levels = tuple(np.linspace(0.1, 2.0, ctx.n_levels).tolist())

    def setup(level, rng):
        return RunSetup(plant=ctx.nominal, x0=ctx.x0, stop_on_settle=False,
                        elements=(TorqueResponse(ctx.control_period, level),))
    return Criterion("torque-response", "tau_k = tau_{k-1} + k (tau_des - tau_{k-1}) every "
                     "2 ms", "k", levels, 1, setup, success="balanced")


register_criterion("parameters", _parameter_criteria)
register_criterion("initial-angle", _initial_angle)
register_criterion("pulses", _pulses)
register_criterion("noise", _noise)
register_criterion("delay", _delay)
register_criterion("actuator", _actuator)
register_criterion("velocity-noise", _velocity_noise)
register_criterion("torque-noise", _torque_noise)
register_criterion("torque-response", _torque_response)
register_criterion("damping", _damping)


def build_criteria(ctx: SuiteContext, names=None) -> list[Criterion]:
    """The criteria of the registered groups ``names`` (default: all), expanded."""
    names = list(CRITERIA) if names is None else list(names)
    out: list[Criterion] = []
    for n in names:
        if n not in CRITERIA:
            raise ConfigError(f"--criteria: unknown {n!r}; known: {', '.join(CRITERIA)}")
        made = CRITERIA[n](ctx)
        out.extend(made if isinstance(made, list) else [made])
    return out


# --- running ------------------------------------------------------------------------------------
@dataclass
class SuiteResult:
    """Every run (a DataFrame, one row each) and the scores derived from it."""

    runs: object  # pandas.DataFrame
    controllers: tuple
    criteria: tuple  # of Criterion
    config: dict

    def scores(self) -> list[dict]:
        """Per (criterion, controller): runs, successes, score with its Wilson 95 % interval;
        then per controller the overall score (mean of its criteria's scores)."""
        rows = []
        df = self.runs
        g = df.groupby(["criterion", "controller"], sort=False)
        counts = {k: (int(v["success"].sum()), int(v["success"].size)) for k, v in g}
        groups = dict(iter(g))
        q_u = balance_residual_column(df.columns)
        for c in self.criteria:
            for name in self.controllers:
                k, n = counts[(c.name, name)]
                lo, hi = wilson_interval(k, n)
                ok = groups[(c.name, name)]
                ok = ok[ok["success"].astype(bool)]

                def median(col, ok=ok):
                    v = ok[col].to_numpy(float)
                    v = v[np.isfinite(v)]
                    return float(np.median(v)) if v.size else None
                rows.append({"criterion": c.name, "controller": name, "runs": n,
                             "success": c.success if self.config.get("loop", {}).get(
                                 "name", "ideal") == "ideal" else "balanced",
                             "settled": k, "score": k / n, "wilson_low": lo,
                             "wilson_high": hi, "median_residual_q_u": median(q_u),
                             "median_control_energy": median("control_energy")})
        for name in self.controllers:
            s = [r["score"] for r in rows if r["controller"] == name]
            rows.append({"criterion": "overall", "controller": name, "success": "mean",
                         "runs": int(sum(counts[(c.name, name)][1] for c in self.criteria)),
                         "settled": int(sum(counts[(c.name, name)][0] for c in self.criteria)),
                         "score": float(np.mean(s)), "wilson_low": None, "wilson_high": None,
                         "median_residual_q_u": None, "median_control_energy": None})
        return rows

    def level_table(self):
        """Per (criterion, level, controller): the fraction of runs that succeeded."""
        df = self.runs
        return (df.groupby(["criterion", "level", "controller"], sort=False)["success"]
                .mean().rename("success").reset_index())


def _rng(seed: int, criterion: str, i_level: int, rep: int) -> np.random.Generator:
    """A run's generator: from the seed, the criterion's name, the level index and the
    repetition, so adding a criterion or a level count changes no other criterion's draws."""
    key = zlib.crc32(criterion.encode())
    return np.random.default_rng(np.random.SeedSequence([seed, key, i_level, rep]))


def run_suite(plant: str, controllers, *, scenario: str = "near-upright", criteria=None,
              n_levels: int = 21, repetitions: int = 5, pulse_max: float = 3.0,
              seed: int = 0, t_final: float = 15.0, dt: float = 1e-4,
              progress=None, loop=None, swing_up: bool | None = None) -> SuiteResult:
    """Run every criterion at every level for every controller (the same setups for every
    controller: a paired comparison). ``progress``: a RunProgress or None. ``loop``: None
    or an IdealLoop (the ideal loop), or a RigLoop (the module docstring). ``swing_up``:
    every controller under the plant's swing-up and catch (True), the balancing law alone
    (False), or None: the swing-up on the rig where the plant has one, else none."""
    import pandas as pd

    _check_suite_options(controllers, n_levels, repetitions, pulse_max, seed)
    entry = plant_entry(plant)
    sc = entry.scenario(scenario)
    nominal = entry.params()
    model = plant_for(nominal)
    ctrls = [make_controller(c, plant, nominal) for c in controllers]
    loop, swing_up = _suite_loop(entry, plant, loop, swing_up, dt)
    rig = loop is not None
    own = swing_up_elements(entry, nominal, "swing-up") if swing_up else ()
    # on the rig every criterion moves the rig's true plant: the damped rigid body
    true_nominal = loop.true_nominal(entry) if rig else nominal
    ctx = SuiteContext(plant, true_nominal, model, tuple(sc.x0), float(t_final), n_levels,
                       repetitions, float(pulse_max), dt=float(dt), loop=loop)
    crits = build_criteria(ctx, criteria)
    setups, sensor_seeds = _draw_setups(crits, seed, rig)
    total = len(ctrls) * sum(len(v) for v in setups.values())
    if progress:
        progress.start(total)
    frames = []
    rig_obs = loop.observers(entry) if rig else None  # the same for every criterion
    for c in crits:
        runs = _criterion_runs(c, setups[c.name], sensor_seeds[c.name], entry, loop, own, dt,
                               rig_obs)
        for name, ctrl in zip(controllers, ctrls, strict=True):
            frames.append(_criterion_frame(c, setups[c.name], runs, name, ctrl, rig,
                                           t_final=t_final, dt=dt, seed=seed))
            if progress:
                progress.advance(len(setups[c.name]), f"{c.name}, {name}")
    if progress:
        progress.finish()
    config = {"version": __version__, "plant": plant, "scenario": scenario,
              "controllers": list(controllers), "criteria": [c.name for c in crits],
              "levels": n_levels, "repetitions": repetitions, "pulse_max_mgl": pulse_max,
              "seed": seed, "t_final": t_final, "dt": dt, "swing_up": swing_up,
              "success": SUCCESS_RIG if rig else SUCCESS,
              "loop": loop.to_dict() if rig else {"name": "ideal"},
              "base": ("the rig's nominal unit (damped rigid plant)" if rig else
                       "nominal plant") + ", scenario's initial state, no scenario disturbance"
              + (", every controller under the swing-up and catch" if swing_up else
                 ", the balancing law alone")}
    return SuiteResult(pd.concat(frames, ignore_index=True), tuple(controllers), tuple(crits),
                       config)


def _check_suite_options(controllers, n_levels, repetitions, pulse_max, seed) -> None:
    if not controllers:
        raise ConfigError("controller: give at least one controller")
    if not (isinstance(n_levels, int) and n_levels >= 2):
        raise ConfigError(f"levels: must be an integer >= 2, got {n_levels!r}")
    if not (isinstance(repetitions, int) and repetitions >= 1):
        raise ConfigError(f"repetitions: must be an integer >= 1, got {repetitions!r}")
    if not (math.isfinite(pulse_max) and pulse_max >= 0):
        raise ConfigError(f"pulse-max: must be finite and >= 0, got {pulse_max!r}")
    if not (isinstance(seed, int) and seed >= 0):
        raise ConfigError(f"seed: must be an integer >= 0, got {seed!r}")


def _suite_loop(entry, plant: str, loop, swing_up, dt: float):
    """(the rig loop on its nominal unit, or None for the ideal loop; whether every
    controller runs under the swing-up), each checked against the plant."""
    rig = loop is not None and loop.name == "rig"
    if swing_up is None:
        swing_up = rig and has_swing_up(entry)
    if not isinstance(swing_up, bool):
        raise ConfigError(f"swing-up: expected true, false or none, got {swing_up!r}")
    if swing_up and not has_swing_up(entry):
        raise ConfigError(f"swing-up: {plant} has no swing-up (it is given for "
                          f"{', '.join(n for n in plant_names() if has_swing_up(plant_entry(n)))})")
    if not rig:
        return None, swing_up
    loop = dataclasses.replace(loop, spread=False)  # the nominal unit
    loop.check_entry(entry)
    loop.period(dt)
    return loop, swing_up


def _draw_setups(crits, seed: int, rig: bool):
    """Each criterion's (level index, level, repetition, setup), drawn from its own streams,
    and on the rig each run's sensor-noise seed (drawn after the setup's own numbers)."""
    setups, sensor_seeds = {}, {}
    for c in crits:
        lst, seeds_c = [], []
        for i, lv in enumerate(c.levels):
            for r in range(c.repetitions):
                rng = _rng(seed, c.name, i, r)
                lst.append((i, float(lv), r, c.setup(lv, rng)))
                if rig:
                    seeds_c.append(int(rng.integers(0, 2**52)))
        setups[c.name], sensor_seeds[c.name] = lst, seeds_c
    return setups, sensor_seeds


def _criterion_runs(c, lst, sensor_seeds, entry, loop, own, dt, rig_obs) -> dict:
    """The batch of one criterion's runs: plants, starts, disturbances, sensors, each run's
    elements (their parameters may differ between levels) and the observers."""
    stop = {s.stop_on_settle for _, _, _, s in lst}
    if len(stop) != 1:
        raise ConfigError(f"criterion {c.name}: its runs disagree on stop_on_settle")
    dist = [s.disturbance for _, _, _, s in lst]
    sensor = [s.sensor for _, _, _, s in lst]
    runs = {"plants": [s.plant for _, _, _, s in lst],
            "x0s": np.array([s.x0 for _, _, _, s in lst], float),
            "dist": None if all(d is None for d in dist) else dist,
            "sensor": None if sensor[0] is None else sensor}
    if loop is not None:  # each run's sensor and hold from its loop, the criterion's
        lps = [s.loop or loop for _, _, _, s in lst]  # elements on the held command, the motor last
        runs["sensor"] = [lp.sensor(entry, dt, sd)
                          for lp, sd in zip(lps, sensor_seeds, strict=True)]
        runs["elements"] = [lp.chain(entry, dt, before=own, between=s.elements)
                            for lp, (_, _, _, s) in zip(lps, lst, strict=True)]
        runs["obs"] = rig_obs
    else:
        from ..observers.rig import Balanced
        from ..observers.standard import default_observers

        runs["elements"] = [own + tuple(s.elements) for _, _, _, s in lst]
        runs["obs"] = default_observers(stop_on_settle=stop.pop()) + (Balanced(),)
    return runs


def _criterion_frame(c, lst, runs: dict, name: str, ctrl, rig: bool, *, t_final, dt, seed):
    """One controller on one criterion's batch: its rows, with the criterion's columns."""
    try:  # one batch, one kernel: simulate checks the runs' part types agree
        table = simulate(runs["plants"], ctrl, runs["x0s"], disturbance=runs["dist"],
                         sensor=runs["sensor"], elements=runs["elements"],
                         observers=runs["obs"], t_final=t_final, dt=dt, seeds=seed)
    except ConfigError as exc:
        raise ConfigError(f"criterion {c.name}: {exc}") from None
    df = table.to_pandas()
    df["success"] = df["balanced" if rig else c.success].astype(bool)
    df["criterion"] = c.name
    df["level_index"] = [i for i, _, _, _ in lst]
    df["level"] = [lv for _, lv, _, _ in lst]
    df["repetition"] = [r for _, _, r, _ in lst]
    df["controller"] = name
    df["x0"] = [list(map(float, s.x0)) for _, _, _, s in lst]
    df["run_config"] = [json.dumps(cfg) for cfg in table.configs]  # re-runnable
    return df


def plot_suite(result: SuiteResult, path_scores, path_levels) -> None:
    """A bar chart of the scores (criteria side by side, one bar per controller, Wilson 95 %
    bars) and a grid of success against level, one panel per criterion."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    scores = result.scores()
    crit = [c.name for c in result.criteria] + ["overall"]
    names = result.controllers
    width = 0.8 / len(names)
    fig, ax = plt.subplots(figsize=(min(14.0, max(7.0, 0.3 * len(crit) * len(names) + 2)), 4.0))
    for j, name in enumerate(names):
        rows = {r["criterion"]: r for r in scores if r["controller"] == name}
        x = np.arange(len(crit)) + (j - (len(names) - 1) / 2) * width
        y = np.array([rows[c]["score"] for c in crit])
        lo = np.array([y[i] - rows[c]["wilson_low"] if rows[c]["wilson_low"] is not None
                       else 0.0 for i, c in enumerate(crit)])
        hi = np.array([rows[c]["wilson_high"] - y[i] if rows[c]["wilson_high"] is not None
                       else 0.0 for i, c in enumerate(crit)])
        ax.bar(x, 100 * y, width, yerr=100 * np.vstack([lo, hi]), capsize=2, color=f"C{j}",
               label=name)
    ax.set_xticks(np.arange(len(crit)), crit, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("runs that succeeded (%)")
    ax.set_ylim(0, 122)  # headroom above 100 % for the legend, clear of the bars
    ax.set_yticks(range(0, 101, 20))
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=len(names), loc="upper center")
    where = result.config.get("loop", {}).get("name", "ideal")
    sw = ", under the swing-up and catch" if result.config.get("swing_up") else ""
    ax.set_title(f"robustness suite on {result.config['plant']}, {where} loop{sw} (overall: "
                 f"mean of the criteria; success per criterion in robustness.json)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path_scores, dpi=120)
    plt.close(fig)

    lv = result.level_table()
    n = len(result.criteria)
    ncol = min(4, n)
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.6 * nrow), squeeze=False)
    for k, c in enumerate(result.criteria):
        ax = axes[k // ncol][k % ncol]
        for j, name in enumerate(names):
            d = lv[(lv["criterion"] == c.name) & (lv["controller"] == name)]
            ax.plot(d["level"], 100 * d["success"], marker="o", ms=3, color=f"C{j}",
                    label=name)
        ax.set_title(f"{c.name} ({c.success if where == 'ideal' else 'balanced'})",
                     fontsize=9)
        ax.set_xlabel(c.level_label, fontsize=8)
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.set_ylim(-5, 105)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if k % ncol == 0:
            ax.set_ylabel("runs that succeeded (%)", fontsize=8)
    for k in range(n, nrow * ncol):
        axes[k // ncol][k % ncol].set_visible(False)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path_levels, dpi=110)
    plt.close(fig)
