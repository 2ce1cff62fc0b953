"""The environments: a batch of plants stepped by the engine's own run loop
(:mod:`underact.simulation.loop`, the kernel :func:`underact.simulate` runs, over the
plant's own ``rhs`` hook: not a copy), with the hardware effects of the realistic loop as
options, behind Gymnasium's ``Env`` and ``VectorEnv``.

One control step holds the action for ``1/control_rate`` s (the input of an
:class:`~underact.elements.external_input.ExternalInput` element) and integrates the plant
over it with RK4 substeps of ``dt``, each environment from its own time. A state or input
that stops being finite ends the environment's run at its last good state and terminates
the episode. With ``motor=True`` the action is the amplifier's voltage and
the plant's input is the motor's torque (or force) at the current speed, ``k_u (V - k_e
q_a')``, evaluated at every RK4 stage by the :class:`~underact.elements.dc_motor.DCMotor`
element's own compiled hook. With ``sensors=True`` the observation is what
:class:`~underact.sensors.lab.LabSensors` reads (encoder counts, Quanser's velocity filters,
``noise_std``), sampled at the control rate; ``delay=1`` applies each action one step late.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..errors import ConfigError
from ..parts import wrap_angles
from ..simulation.loop import META_STATUS, META_U_PREV
from ..simulation.stepper import ExternalStepper

__all__ = ["UnderactuatedEnv", "UnderactuatedVectorEnv", "ControllerPolicy", "ENV_IDS",
           "register_envs", "make_batch"]

# id -> (plant, task, the registration's own kwargs)
ENV_IDS = {
    "underact/RotaryPendulum-v0": ("qube-servo-2", "balance", {}),
    "underact/RotaryPendulumSwingUp-v0": ("qube-servo-2", "swing-up", {}),
    "underact/CartPole-v0": ("cart-pole", "balance", {}),
    "underact/InertiaWheel-v0": ("inertia-wheel", "balance", {}),
}
TASKS = ("balance", "swing-up")
EPISODE_STEPS = 5000  # 10 s at the default 500 Hz
CONTROL_WEIGHT = 0.01  # the reward's weight of (u / u_max)^2

@dataclass
class _Batch:
    """N plants of one kind under one task: the state, the parameters, the hardware effects,
    and their random draws. Both environments are views of one of these."""

    n: int
    plant: str
    task: str
    control_rate: float
    dt: float
    max_episode_steps: int
    motor: bool
    sensors: bool
    noise_std: float
    delay: int
    damping: bool
    uncertainty: float
    initial_spread: float
    angle_limit: float
    u_max: float | None
    model: str | None
    lanes: int | None = None

    def __post_init__(self):  # noqa: C901, PLR0912 (a flat list of independent field checks)
        from ..registry import plant_entry, plant_for

        if self.task not in TASKS:
            raise ConfigError(f"task: must be one of {', '.join(TASKS)}, got {self.task!r}")
        self.entry = plant_entry(self.plant)
        opts = {"model": self.model} if self.model is not None else {}
        self.nominal = self.entry.params(damping=self.damping, **opts)
        self.nominal_plant = plant_for(self.nominal)
        if not (math.isfinite(self.control_rate) and self.control_rate > 0):
            raise ConfigError(f"control_rate: must be finite and > 0 (Hz), got "
                              f"{self.control_rate!r}")
        self.period = 1.0 / self.control_rate
        self.n_sub = round(self.period / self.dt)
        if self.n_sub < 1 or not math.isclose(self.n_sub * self.dt, self.period, rel_tol=1e-9):
            raise ConfigError(f"control_rate: the period 1/{self.control_rate:g} s must be a "
                              f"whole number of integration steps dt = {self.dt:g} s")
        if self.delay not in (0, 1):
            raise ConfigError(f"delay: must be 0 or 1 (control steps), got {self.delay!r}")
        if not (0.0 <= self.uncertainty < 1.0):
            raise ConfigError(f"uncertainty: must lie in [0, 1), got {self.uncertainty!r}")
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ConfigError(f"noise_std: must be finite and >= 0, got {self.noise_std!r}")
        if (self.motor or self.sensors) and (self.entry.motor is None
                                             or self.entry.encoder_resolution is None):
            raise ConfigError(f"motor, sensors: plant {self.plant!r} names no motor or "
                              f"encoders in its registry entry")
        if self.noise_std and not self.sensors:
            raise ConfigError("noise_std: needs sensors=True (the noise is the encoders')")
        elements = []
        if self.motor:
            from ..elements.dc_motor import DCMotor

            m = self.entry.motor
            elements.append(DCMotor(m, compensate_emf=False))
            # the element turns a command into volts by the nominal k_u; an action in volts
            # is given to it times k_u (the same motor), so that it passes through unchanged
            self.action_scale = m.force_per_volt
            self.a_max = m.v_max
        else:
            self.action_scale = 1.0
            if self.u_max is not None:
                self.a_max = float(self.u_max)
            elif self.entry.motor is not None:
                self.a_max = self.entry.motor.stall
            elif getattr(self.nominal, "u_rated", None) is not None:
                self.a_max = float(self.nominal.u_rated)
            else:
                raise ConfigError(f"u_max: plant {self.plant!r} names no motor or rated input; "
                                  f"give the action's bound u_max")
        if not (math.isfinite(self.a_max) and self.a_max > 0):
            raise ConfigError(f"u_max: must be finite and > 0, got {self.a_max!r}")
        self.engine = ExternalStepper(self.nominal_plant, elements, self.n, self.dt,
                                      lanes=self.lanes)
        if self.sensors:
            from ..sensors.lab import LabSensors

            self.sensor = LabSensors(period=self.period,
                                     resolution=tuple(self.entry.encoder_resolution),
                                     noise_std=(self.noise_std, self.noise_std))
            self.measure = self.sensor.hooks["measure"]
        self.fields = tuple(self.nominal_plant.uncertain_fields)
        self.p_nominal = self.nominal_plant.packed()
        self.X = self.engine.X  # the engine's state table, (n, 4): each env's its row
        self.A_prev = np.zeros(self.n)
        self.k = np.zeros(self.n, dtype=np.int64)
        if self.sensors:  # each env's sensor: its packed parameters and discrete state, a row
            self.S_p = np.zeros((self.n, len(self.sensor.packed(dt=self.dt, n_states=4))))
            self.S_d = np.zeros((self.n, len(self.sensor.initial_discrete(n_states=4))))
            self.measure_rows = _measure_rows(self.measure)
        self.all = np.arange(self.n)

    # --- per env -------------------------------------------------------------------------
    def reset_one(self, i: int, rng: np.random.Generator, options: dict | None) -> None:
        """Draw env i's plant (within ``uncertainty``) and start, from ``rng``."""
        options = options or {}
        if self.uncertainty > 0:
            f = rng.uniform(1 - self.uncertainty, 1 + self.uncertainty, size=len(self.fields))
            p = self.nominal.perturbed(**dict(zip(self.fields, f.tolist(), strict=True)))
            p_plant = type(self.nominal_plant)(p).packed()
        else:  # the nominal plant, packed once
            p_plant = self.p_nominal
        if "x0" in options:
            x0 = np.asarray(options["x0"], float)
            if x0.shape != (4,) or not np.all(np.isfinite(x0)):
                raise ConfigError(f"options x0: expected 4 finite values, got {x0!r}")
        else:
            h = self.initial_spread
            x0 = rng.uniform(-h, h, size=4) * np.array([0.5, 0.5, 1.0, 0.5])
            if self.task == "swing-up":
                x0[2] += math.pi
        self.engine.reset(i, x0, p_plant)
        self.A_prev[i] = 0.0
        self.k[i] = 0
        if self.sensors:
            seed = int(rng.integers(0, 2**53))
            s = type(self.sensor)(period=self.sensor.period, resolution=self.sensor.resolution,
                                  noise_std=self.sensor.noise_std, seed=seed)
            self.S_p[i] = s.packed(dt=self.dt, n_states=4)
            self.S_d[i] = s.initial_discrete(n_states=4)

    # --- the envs idx at once (an index array), no Python per env -----------------------
    def observe(self, idx) -> np.ndarray:
        """The envs' observations (len(idx), 4): the (measured) states with q_u wrapped to
        (-pi, pi]. With sensors, each env's sensor samples its state first (compiled, in
        one loop over the envs)."""
        if self.sensors:
            k = self.k[idx]
            self.measure_rows(np.asarray(idx, np.int64), k * self.n_sub, k * self.period,
                              self.X, self.S_d, self.S_p)
            y = self.S_d[idx, :4]
        else:
            y = self.X[idx]  # fancy indexing: a copy
        y[:, 2] = wrap_angles(y[:, 2])
        return y

    # --- all envs ------------------------------------------------------------------------
    def step(self, actions, mask) -> None:
        """Advance the envs where ``mask`` by one control period under ``actions``."""
        a = np.clip(np.asarray(actions, float).reshape(self.n), -self.a_max, self.a_max)
        applied = self.A_prev.copy() if self.delay else a
        if self.delay:
            self.A_prev[mask] = a[mask]
        idx = np.flatnonzero(mask)
        self.engine.step(idx, applied[idx] * self.action_scale, self.k[idx] * self.n_sub,
                         self.n_sub)
        self.k[idx] += 1

    def reward(self, idx, actions) -> np.ndarray:
        """cos(q_u) - CONTROL_WEIGHT (a / a_max)^2 of the envs idx under their actions: 1
        upright at rest, -1 hanging."""
        a = np.clip(np.asarray(actions, float).reshape(-1), -self.a_max, self.a_max)
        return np.cos(self.X[idx, 2]) - CONTROL_WEIGHT * (a / self.a_max) ** 2

    def terminated(self, idx) -> np.ndarray:
        """Not finite (a state or input stopped being finite), or (balance) the pendulum
        beyond ``angle_limit``."""
        bad = self.engine.META[idx, META_STATUS] != 0
        if self.task == "balance":
            bad |= np.abs(wrap_angles(self.X[idx, 2])) > self.angle_limit
        return bad

    def info(self, i: int) -> dict:
        """The true state, the time and the plant's input at that state (under the last
        action)."""
        return {"state": self.X[i].copy(), "t": float(self.k[i] * self.period),
                "plant_input": float(self.engine.META[i, META_U_PREV])}


_ONE = np.array([0])  # the single environment's row
_MEASURE_ROWS: dict = {}


def _measure_rows(measure):
    """A compiled loop of the sensor's ``measure`` hook over the rows idx (each at its own
    step and time), compiled once per process and hook."""
    if measure in _MEASURE_ROWS:
        return _MEASURE_ROWS[measure]
    import numba

    @numba.njit(nogil=True)
    def rows(idx, k, t, X, S_d, S_p):
        for j in range(idx.shape[0]):
            i = idx[j]
            measure(k[j], t[j], X[i], S_d[i], S_p[i])

    _MEASURE_ROWS[measure] = rows
    return rows


def _spaces(batch: _Batch):
    from gymnasium import spaces

    obs = spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64)
    act = spaces.Box(-batch.a_max, batch.a_max, shape=(1,), dtype=np.float64)
    return obs, act


def make_batch(n: int, plant: str = "qube-servo-2", task: str = "balance", *,
               control_rate: float = 500.0, dt: float = 1e-4, max_episode_steps=None,
               motor: bool = False, sensors: bool = False, noise_std: float = 0.0,
               delay: int = 0, damping: bool = False, uncertainty: float = 0.0,
               initial_spread: float = 0.1, angle_limit: float = 0.6, u_max=None,
               model=None, lanes=None) -> _Batch:
    """The batch behind both environments (the keyword arguments are theirs)."""
    if max_episode_steps is None:
        max_episode_steps = EPISODE_STEPS
    return _Batch(int(n), plant, task, float(control_rate), float(dt), int(max_episode_steps),
                  bool(motor), bool(sensors), float(noise_std), int(delay), bool(damping),
                  float(uncertainty), float(initial_spread), float(angle_limit),
                  None if u_max is None else float(u_max), model, lanes)


class UnderactuatedEnv(gymnasium.Env):
    """One plant of the library as a Gymnasium environment (docs/envs.md)."""

    metadata = {"render_modes": []}

    def __init__(self, plant: str = "qube-servo-2", task: str = "balance", **kwargs):
        self.batch = make_batch(1, plant, task, **kwargs)
        self.observation_space, self.action_space = _spaces(self.batch)
        self.max_episode_steps = self.batch.max_episode_steps

    def reset(self, *, seed=None, options=None):
        """A new episode: the start (and, with ``uncertainty``, the plant) drawn from
        ``self.np_random``, or ``options={"x0": [...]}``; returns (observation, info)."""
        super().reset(seed=seed)
        self.batch.reset_one(0, self.np_random, options)
        return self.batch.observe(_ONE)[0], self.batch.info(0)

    def step(self, action):
        """One control period under ``action`` (clipped to the action space): returns
        (observation, reward, terminated, truncated, info)."""
        self.batch.step(np.asarray(action, float).reshape(1), np.array([True]))
        obs = self.batch.observe(_ONE)[0]
        return (obs, float(self.batch.reward(_ONE, action)[0]),
                bool(self.batch.terminated(_ONE)[0]), False, self.batch.info(0))

class UnderactuatedVectorEnv(VectorEnv):
    """``num_envs`` plants stepped together by the compiled batch stepper; resets with
    ``seed`` seed sub-env i with ``seed + i`` (as Gymnasium's ``SyncVectorEnv``), and a
    sub-env that ended is reset on the next step (``AutoresetMode.NEXT_STEP``)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, plant: str = "qube-servo-2",
                 task: str = "balance", **kwargs):
        self.batch = make_batch(num_envs, plant, task, **kwargs)
        self.num_envs = int(num_envs)
        self.single_observation_space, self.single_action_space = _spaces(self.batch)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs = [None] * self.num_envs
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        """Reset every sub-environment: ``seed`` s seeds sub-environment i with s + i (a list
        gives one seed each); returns (observations, {})."""
        from gymnasium.utils import seeding

        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
        for i, s in enumerate(seeds):
            if s is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(s)
            self.batch.reset_one(i, self._rngs[i], options)
        self._steps[:] = 0
        self._autoreset[:] = False
        return self.batch.observe(self.batch.all), {}

    def step(self, actions):
        """One control period of every sub-environment; one that ended on the previous step
        is reset instead (its action ignored, reward 0): returns (observations, rewards,
        terminations, truncations, {})."""
        actions = np.asarray(actions, float).reshape(self.num_envs)
        live = ~self._autoreset
        self.batch.step(actions, live)
        for i in np.flatnonzero(~live):  # the envs that ended: a new episode
            self.batch.reset_one(int(i), self._rngs[i], None)
        self._steps = np.where(live, self._steps + 1, 0)
        everyone = self.batch.all
        obs = self.batch.observe(everyone)
        rew = np.where(live, self.batch.reward(everyone, actions), 0.0)
        term = live & self.batch.terminated(everyone)
        trunc = live & ~term & (self._steps >= self.batch.max_episode_steps)
        self._autoreset = term | trunc
        return obs, rew, term, trunc, {}


class ControllerPolicy:
    """An underact controller as a policy: ``policy(obs) -> action``.

    The law is evaluated on the observation at each control step and held; the controller's
    own state (the RBF weights, the estimator of ``a``) is integrated over the step by RK4
    with the observation held, as in a sampled loop. For an environment with ``motor=True``
    the torque (or force) is turned into volts through the plant's motor,
    ``V = u / k_u + k_e q_a'``. Call :meth:`reset` with each episode.
    """

    def __init__(self, controller, env):
        from ..controllers.base import HeldLaw
        from ..controllers.wrapped import unwrap

        batch = getattr(getattr(env, "unwrapped", env), "batch", None)
        if batch is None:
            raise ConfigError("env: expected an underact environment")
        self.controller, own = unwrap(controller)
        if own:
            raise ConfigError("controller: give it without elements (saturation and the like); "
                              "the environment clips the action at its own bound")
        self.period = batch.period
        if batch.motor:
            from ..elements.dc_motor import DCMotor

            self.motor = DCMotor(batch.entry.motor)  # its volts(): V = u / k_u + k_e q_a'
        else:
            self.motor = None
        self._law = HeldLaw(self.controller)
        self.reset()

    def reset(self) -> None:
        """The controller's state back to its start."""
        self.w = np.ascontiguousarray(self.controller.initial_state(), dtype=np.float64)
        self.t = 0.0

    def __call__(self, obs) -> np.ndarray:
        y = np.ascontiguousarray(np.asarray(obs, float).reshape(4))
        u, k1 = self._law(self.t, y, self.w)
        self.w = self._law.advance(self.t, y, self.w, self.period, k1)
        self.t += self.period
        if self.motor is not None:
            u = float(self.motor.volts(u, y[1]))
        return np.array([u], dtype=np.float64)


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (each with its vector entry point)."""
    from ..registry import plant_entry

    for env_id, (plant, task, extra) in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        kwargs = {"plant": plant, "task": task, **extra}
        entry = plant_entry(plant)
        if entry.motor is None and entry.params().u_rated is None:
            # no motor and no rated torque: the action's bound is m g l, the torque that
            # holds the pendulum horizontal
            kwargs["u_max"] = entry.params().mgl
        gymnasium.register(env_id, entry_point="underact.envs.core:UnderactuatedEnv",
                           vector_entry_point="underact.envs.core:UnderactuatedVectorEnv",
                           max_episode_steps=EPISODE_STEPS, kwargs=kwargs)
