"""MuJoCo as an independent physics engine: an MJCF model from a plant's own parameters, and
runs of the unforced plant, a given input or any controller on it.

A plant offers MuJoCo with a method ``to_mjcf(eps)`` that returns the MJCF text of its
rigid-body model; its two hinge or slide joints carry the names of the plant's positions
(``state_names[0]`` for q_a, ``state_names[2]`` for q_u), in whatever order the body tree
puts them (the inertia wheel's actuated joint is the child), the actuator drives q_a with
gear 1 and no limit, and a disturbance F_d enters as ``qfrc_applied`` on q_u. MuJoCo
integrates with its RK4 at the run's step.

MuJoCo refuses principal inertias that break the triangle inequality (A + B >= C) or fall
below about 1e-15, so a slender link gets a tiny inertia ``eps * J`` about its length and a
link whose inertia is given about one axis only gets ``eps * I`` about its length. With
``eps = 1e-10`` the mass matrix matches the analytic one to about 1e-11 relative. Only a
physical rigid body has a MuJoCo model: the rotary pendulum's ``reduced`` model (the
paper's eq. 61) is not one, so it needs ``model="rigid"``.

``mujoco`` is an optional dependency (``pip install underact[mujoco]``).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from ..parts import wrap_pi
from ..registry import plant_for

__all__ = ["EPS", "mujoco_model", "joint_addresses", "mass_matrix", "simulate_mujoco",
           "MujocoRun"]

EPS = 1e-10


def _mujoco():
    try:
        import mujoco
    except ImportError as exc:
        raise ConfigError("physics: MuJoCo is not installed (pip install mujoco, or "
                          "pip install underact[mujoco])") from exc
    return mujoco


def mujoco_model(params, *, dt: float = 1e-4, eps: float = EPS):
    """The compiled ``mujoco.MjModel`` of a plant's parameters, stepping RK4 at ``dt``."""
    mujoco = _mujoco()
    plant = plant_for(params)
    if not hasattr(plant, "to_mjcf"):
        raise ConfigError(f"physics: the plant type {type(plant).__name__} has no MuJoCo "
                          f"model (it defines no to_mjcf)")
    if not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"dt: must be finite and > 0, got {dt!r}")
    xml = plant.to_mjcf(eps=eps).replace("__DT__", repr(float(dt)))
    return mujoco.MjModel.from_xml_string(xml)


def joint_addresses(m, params) -> tuple[np.ndarray, np.ndarray]:
    """(qpos addresses, dof addresses) of (q_a, q_u) in the model ``m``: the joints named
    like the plant's positions; a model without them is a ConfigError."""
    mujoco = _mujoco()
    plant = plant_for(params)
    names = [plant.state_names[i] for i in plant.position_indices]
    qpos, dof = [], []
    for n in names:
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        if j < 0:
            raise ConfigError(f"physics: the MuJoCo model of {type(plant).__name__} has no "
                              f"joint named {n!r} (the plant's position names: "
                              f"{', '.join(names)})")
        qpos.append(int(m.jnt_qposadr[j]))
        dof.append(int(m.jnt_dofadr[j]))
    return np.array(qpos), np.array(dof)


def mass_matrix(params, q, *, eps: float = EPS) -> np.ndarray:
    """MuJoCo's mass matrix (``mj_fullM``) at configuration ``q = (q_a, q_u)``, in that
    order."""
    mujoco = _mujoco()
    m = mujoco_model(params, eps=eps)
    d = mujoco.MjData(m)
    qa, dof = joint_addresses(m, params)
    d.qpos[qa] = np.asarray(q, float)
    mujoco.mj_forward(m, d)
    out = np.zeros((m.nv, m.nv))
    try:  # MuJoCo >= 3.3 takes the data; earlier releases took the packed d.qM
        mujoco.mj_fullM(m, d, out)
    except TypeError:
        mujoco.mj_fullM(m, out, d.qM)
    return out[np.ix_(dof, dof)]


class MujocoRun:
    """A run on MuJoCo: times ``t`` (s), plant states ``x`` (n, 4), inputs ``u`` (n,),
    ``diverged`` with its time and reason (the normal form's domain or a non-finite state),
    and ``metrics``: the observers' columns, the same compiled observers as
    :func:`underact.simulate` runs."""

    def __init__(self, t, x, u, diverged=False, divergence_time_s=math.nan, reason=None,
                 metrics=None):
        self.t, self.x, self.u = t, x, u
        self.diverged, self.divergence_time_s, self.reason = diverged, divergence_time_s, reason
        self.metrics = dict(metrics or {})


def simulate_mujoco(params, x0, *, t_final: float, dt: float = 1e-4, controller=None,
                    u=None, disturbance=None, sensor=None, elements: tuple = (),
                    observers: tuple | None = None, stop_on_settle: bool = False,
                    save_every: int = 1, eps: float = EPS) -> MujocoRun:
    """Run the plant on MuJoCo from ``x0 = [q_a, q_a', q_u, q_u']`` for ``t_final`` s.

    The input is ``controller`` (any underact controller: its law is evaluated at the start
    of every step and held over it, its own state integrated by RK4 with the plant state
    held), or ``u(t)`` (a callable), or none. ``disturbance``: F_d(t) on q_u (any underact
    disturbance, or a callable), held over each step. ``sensor`` and ``elements`` are the
    same parts as :func:`underact.simulate` takes (a controller's own elements included),
    run through their own compiled hooks at the start of every step: no second copy of
    them. ``observers`` (default: the standard metrics) run through their compiled hooks
    on [x, w] after every step, as in the kernel. A controlled run stops when the state
    leaves the controller's normal-form domain or stops being finite, or once settled with
    ``stop_on_settle``.
    """
    mujoco = _mujoco()
    if controller is not None and u is not None:
        raise ConfigError("simulate_mujoco: give a controller or u, not both")
    x0 = np.asarray(x0, float)
    if x0.shape != (4,) or not np.all(np.isfinite(x0)):
        raise ConfigError(f"x0: expected 4 finite values [q_a, q_a', q_u, q_u'], got {x0!r}")
    n_steps = int(round(t_final / dt))
    if n_steps < 1:
        raise ConfigError(f"t_final: must be at least one step dt = {dt}, got {t_final!r}")
    if not (isinstance(save_every, int) and save_every >= 1):
        raise ConfigError(f"save_every: must be an integer >= 1, got {save_every!r}")
    m = mujoco_model(params, dt=dt, eps=eps)
    d = mujoco.MjData(m)
    (pa, pu), (va, vu) = joint_addresses(m, params)
    d.qpos[[pa, pu]] = x0[[0, 2]]
    d.qvel[[va, vu]] = x0[[1, 3]]
    mujoco.mj_forward(m, d)
    loop = _MujocoLoop(params, dt, n_steps, controller, u, sensor, elements, observers,
                       stop_on_settle)
    ts, xs, us = [], [], []
    x = np.empty(4)
    for k in range(n_steps + 1):
        t = k * dt
        x[0], x[1], x[2], x[3] = d.qpos[pa], d.qvel[va], d.qpos[pu], d.qvel[vu]
        if not np.all(np.isfinite(x)):
            loop.diverge(t, "state not finite")
            break
        step = loop.input(k, t, x)
        if step is None:  # left the domain
            break
        uk, u_cmd, flag, active, yc, k1 = step
        loop.observe(k, t, x, uk, u_cmd, flag)
        if k % save_every == 0 or k == n_steps or loop.stopped:  # the last state is kept
            ts.append(t)
            xs.append(x.copy())
            us.append(float(uk))
        if k == n_steps or loop.stopped:
            break
        if loop.law is not None and active:  # RK4 on w with x (or y) held
            loop.w = loop.law.advance(t, yc, loop.w, dt, k1)
        d.ctrl[0] = uk
        d.qfrc_applied[:] = 0.0
        if disturbance is not None:
            d.qfrc_applied[vu] = float(disturbance(t))
        mujoco.mj_step(m, d)
    return MujocoRun(np.array(ts), np.array(xs), np.array(us), loop.diverged, loop.t_div,
                     loop.reason, loop.metrics())


class _MujocoLoop:
    """The parts of :func:`simulate_mujoco` around the MuJoCo step: the sensor, the gating
    element, the controller's held law, the elements and the observers, each through its
    own compiled hooks, in the kernel's order."""

    def __init__(self, params, dt, n_steps, controller, u, sensor, elements, observers,
                 stop_on_settle):
        from ..observers.standard import ObserverContext, default_observers

        self.dt, self.n_steps, self.u = dt, n_steps, u
        self.law = self.controller = None
        if controller is not None:
            from ..controllers.wrapped import unwrap

            controller, own = unwrap(controller)
            elements = tuple(own) + tuple(elements)
        self.elements = tuple(elements)
        self.elems = []
        for e in self.elements:
            if e.n_continuous:
                raise ConfigError(f"simulate_mujoco: element {type(e).__name__} has continuous "
                                  f"state, which the MuJoCo loop does not integrate")
            self.elems.append((e.hooks["sample"], e.hooks["apply"],
                               np.asarray(e.packed(dt=dt), float),
                               np.array(e.initial_discrete(), float)))
        gates = [i for i, e in enumerate(self.elements) if getattr(e, "gates_controller", False)]
        self.gate = gates[0] if gates else None
        self.wrap = (int(getattr(self.elements[self.gate], "wraps_angle", -1))
                     if self.gate is not None else -1)
        self.sensor = sensor
        if sensor is not None:
            if controller is None:
                raise ConfigError("sensor: a sensor needs a controller (it feeds the controller)")
            self.measure = sensor.hooks["measure"]
            self.s_p = np.asarray(sensor.packed(dt=dt, n_states=4), float)
            self.s_d = np.array(sensor.initial_discrete(n_states=4), float)
        self.w = None
        if controller is not None:
            from ..controllers.base import HeldLaw

            self.controller, self.law = controller, HeldLaw(controller)
            self.nf_p = controller.normal_form.packed()
            self.w = np.ascontiguousarray(controller.initial_state(), dtype=np.float64)
            self.in_domain = controller.normal_form.hooks["in_domain"]
        model = plant_for(params)
        self.obs = tuple(observers) if observers is not None else default_observers(
            stop_on_settle=stop_on_settle)
        self.ctx = ObserverContext(dt=dt, t_final=n_steps * dt,
                                   state_names=tuple(model.state_names),
                                   position_indices=tuple(model.position_indices),
                                   periodic_indices=(self.wrap,) if self.wrap >= 0 else ())
        self.o_hooks = [(o.hooks["start"], o.hooks["update"], np.asarray(o.packed(self.ctx), float),
                         np.array(o.initial(self.ctx), float)) for o in self.obs]
        self.diverged, self.t_div, self.reason, self.stopped = False, math.nan, None, False
        self.t_reached = 0.0

    def diverge(self, t: float, reason: str) -> None:
        self.diverged, self.t_div, self.reason = True, t, reason

    def _controller_view(self, k: int, t: float, x: np.ndarray):
        """(active, x and y as the controller sees them): the sensor's reading y, the gating
        element's decision, the caught angle wrapped as the kernel wraps it."""
        y = x
        if self.law is not None and self.sensor is not None:
            self.measure(k, t, x, self.s_d, self.s_p)
            y = self.s_d[:4].copy()
        active = True
        if self.gate is not None:  # the switching element decides first (as in the kernel)
            g_sample, _, g_p, g_d = self.elems[self.gate]
            g_sample(k, t, 0.0, x, _C_EMPTY, g_d, g_p)
            active = g_d[0] != 0.0
        xc, yc = x, y
        if self.wrap >= 0 and active:  # as the kernel: the controller sees the angle wrapped
            xc, yc = x.copy(), y.copy()
            xc[self.wrap], yc[self.wrap] = wrap_pi(x[self.wrap]), wrap_pi(y[self.wrap])
        return active, xc, yc

    def input(self, k: int, t: float, x: np.ndarray):
        """(u, u_cmd, flag, active, y seen, law's w') at step k, or None where the state left
        the normal form's domain (the run's end)."""
        active, xc, yc = self._controller_view(k, t, x)
        law, k1 = self.law, None
        if law is not None and active and not (self.in_domain(xc, self.nf_p)
                                               and self.in_domain(yc, self.nf_p)):
            self.diverge(t, "left the normal form's domain")
            return None
        if law is not None and active:
            uk, k1 = law(t, yc, self.w)
        elif law is not None:  # the controller rests: u_cmd = 0, its state held
            uk, k1 = 0.0, np.zeros_like(self.w)
        elif self.u is not None:
            uk = float(self.u(t))
        else:
            uk = 0.0
        u_cmd, flag = float(uk), 0.0
        for i, (sample, apply, e_p, e_d) in enumerate(self.elems):
            if i != self.gate:
                sample(k, t, uk, x, _C_EMPTY, e_d, e_p)
            uk, f = apply(t, uk, x, _C_EMPTY, e_d, e_p, _C_EMPTY)
            flag = max(flag, f)
        return uk, u_cmd, flag, active, yc, k1

    def observe(self, k, t, x, uk, u_cmd, flag) -> None:
        """The observers on [x, w] (start at k = 0, update after): as the kernel's."""
        X = np.concatenate([x, self.w]) if self.law is not None else x.copy()
        self.t_reached = t
        if k == 0:
            for start, _, o_p, acc in self.o_hooks:
                start(acc, o_p, 0.0, X, float(uk), u_cmd, flag)
        else:
            for _, update, o_p, acc in self.o_hooks:
                if update(acc, o_p, t, self.dt, X, float(uk), u_cmd, flag):
                    self.stopped = True

    def metrics(self) -> dict:
        """The observers', the elements' and the controller's columns, and how it ended."""
        from ..simulation.simulate import RunInfo

        info = RunInfo(dt=self.dt, t_end=self.n_steps * self.dt, t_reached=self.t_reached,
                       diverged=self.diverged, stopped_early=self.stopped,
                       state_names=self.ctx.state_names,
                       position_indices=self.ctx.position_indices)
        metrics = {}
        for o, (_, _, _, acc) in zip(self.obs, self.o_hooks, strict=True):
            metrics.update(o.columns(acc, info))
        metrics = {k: (None if isinstance(v, float) and math.isnan(v) else v)
                   for k, v in metrics.items()}
        for e, (_, _, _, e_d) in zip(self.elements, self.elems, strict=True):
            if hasattr(e, "columns"):  # an element's own columns
                metrics.update(e.columns(e_d))
        if self.law is not None and not self.diverged:
            metrics.update(self.controller.final_metrics(self.w))
        metrics.update({"diverged": bool(self.diverged), "divergence_reason": self.reason,
                        "divergence_time_s": float(self.t_div) if self.diverged else None,
                        "t_reached": self.t_reached})
        return metrics


_C_EMPTY = np.zeros(0)  # the elements' continuous state: none in the MuJoCo loop
