"""Gain search: bandwidth, pole spread and adaptive gain that minimise the settling time.

The design is parametrised by the slowest pole magnitude lambda, a spread factor r
(poles -lambda r^k, k = 0..n-1, so r = 1 is a repeated pole) and Gamma. Each candidate
runs on every scenario at once (one batch of the compiled engine, early exit once
settled). The score is the mean settling time, with a run that does not settle counted
as ``t_final + 5`` s, plus penalties for peak |u| above ``u_max`` (10 s per unit of
relative excess) and for divergence (20 s a run). Nelder-Mead in (log lambda, log r,
log10 Gamma) from a seeded initial simplex; the best design seen is returned, so the
result is never worse than the start, which is evaluated first. With ``saturate`` the runs
use the actuator-saturation wrapper at u_max instead of the peak-torque penalty.

With ``robust`` (a :class:`RobustSet`) every candidate runs instead on ``n_plants`` plants
drawn around the nominal one (each uncertain parameter times a factor uniform in
[1 - spread, 1 + spread]), the same draws for every candidate (common random numbers),
from each scenario's initial state. The score then ranks first the lower bound of the
Wilson 95 % interval of the success rate (100 s per unit), then the median settling time of
the runs that settled, then the peak-|u| penalty.

With ``loop`` a :class:`~underact.loops.RigLoop` (``tune --loop rig --robust``) every
candidate runs in the rig's loop instead, on the same draws with the rig's spread, each
scenario to its horizon: the amplifier's limit is then a hard constraint of the loop
itself (no u_max is needed), success is ``balanced``, and the score ranks first the Wilson
lower bound of the balanced rate (100 s per unit), then the median pendulum residual of
the balanced runs over the last second (in units of the balance tolerance, half a point
each). The search starts from the plant's ``hardware`` design where it has one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from ..controllers.design import gains_from_poles
from ..controllers.finite_time import FiniteTimeController, FiniteTimeDesign
from ..controllers.presets import preset_design
from ..controllers.wrapped import Saturated
from ..disturbances.sine import SineDisturbance
from ..errors import ConfigError
from ..observers.rig import balance_residual_column
from ..registry import plant_entry, random_plants
from ..simulation.simulate import simulate
from .stats import wilson_interval

__all__ = ["TuneResult", "tune", "design_from_params", "score_design", "score_robust",
           "score_rig", "RobustSet"]


@dataclass(frozen=True)
class RobustSet:
    """The uncertainty a robust design is made for: n_plants draws at +-spread (seeded)."""

    spread: float = 0.2
    n_plants: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.spread, (int, float)) and 0 < self.spread < 1):
            raise ConfigError(f"uncertainty: must lie in (0, 1), got {self.spread!r}")
        if not (isinstance(self.n_plants, int) and self.n_plants >= 1):
            raise ConfigError(f"plants: must be an integer >= 1, got {self.n_plants!r}")

    def to_dict(self) -> dict:
        """The set as plain values, with a description of the distribution."""
        return {"spread": self.spread, "n_plants": self.n_plants, "seed": self.seed,
                "distribution": "uniform factor per uncertain parameter"}


def poles_from_bandwidth(lam: float, spread: float, n: int) -> np.ndarray:
    """Poles -lam * spread^k, k = 0..n-1 (lam: slowest, 1/s; spread >= 1)."""
    if not (math.isfinite(lam) and lam > 0):
        raise ConfigError(f"lambda: must be finite and > 0, got {lam!r}")
    if not (math.isfinite(spread) and spread >= 1):
        raise ConfigError(f"spread: must be finite and >= 1, got {spread!r}")
    return -lam * spread ** np.arange(n)


def design_from_params(lam: float, spread: float, gamma: float, base: FiniteTimeDesign,
                       name: str = "tuned-search", a_factor: float | None = None
                       ) -> FiniteTimeDesign:
    """``base`` with the gains placing the linear analog's poles at ``-lam spread^k``.

    Parameters
    ----------
    lam : float
        Slowest pole magnitude (1/s).
    spread : float
        Ratio of successive pole magnitudes (>= 1; 1 is a repeated pole).
    gamma : float
        The adaptive gain Gamma of eq. (55).
    base : FiniteTimeDesign
        Every other field comes from it.
    name : str
        The new design's name.
    a_factor : float, optional
        Replaces ``base.a_factor`` when given.

    Returns
    -------
    FiniteTimeDesign
    """
    beta = tuple(gains_from_poles(poles_from_bandwidth(lam, spread, base.n)))
    d = base.with_(beta=beta, gamma=float(gamma), name=name)
    return d if a_factor is None else d.with_(a_factor=float(a_factor))


def preset_start(plant: str, preset: str = "tuned") -> tuple[float, float, float]:
    """(lambda, spread, Gamma) closest to the plant's preset (``tuned`` or ``hardware``):
    the slowest pole magnitude, the geometric mean ratio of the pole magnitudes, the
    preset's Gamma."""
    entry = plant_entry(plant)
    poles = entry.hardware_poles if preset == "hardware" else entry.tuned_poles
    mags = np.sort(np.abs(np.asarray(poles, dtype=np.complex128)))
    n = mags.size
    spread = float((mags[-1] / mags[0]) ** (1.0 / (n - 1))) if n > 1 else 2.0
    return float(mags[0]), max(spread, 1.05), float(entry.tuned_gamma)


@dataclass
class TuneResult:
    """The outcome of :func:`tune`: the best design seen and its score, the start's score,
    their parameters (lambda, spread, Gamma, a_factor), the number of evaluations, every
    evaluation's record (``history``) and whether the best design is feasible (every run
    settled, peak |u| within ``u_max``)."""

    design: FiniteTimeDesign
    score: float
    start_score: float
    params: dict
    start_params: dict
    evaluations: int
    history: list = field(default_factory=list)
    feasible: bool = False


def _setup(design, plant, scenarios, *, u_max, t_final, saturate):
    """(nominal, controller, scenarios, horizon) shared by both scores."""
    entry = plant_entry(plant)
    nominal = entry.params()
    ctrl = FiniteTimeController(design, nominal, warn=False)
    if saturate:
        if u_max is None:
            raise ConfigError("saturate: needs u_max")
        ctrl = Saturated(ctrl, u_max)
    scs = [entry.scenario(s) for s in scenarios]
    tf = t_final if t_final is not None else max(s.t_final for s in scs)
    return nominal, ctrl, scs, tf


def score_design(design: FiniteTimeDesign, plant: str, scenarios, *, u_max: float | None,
                 dt: float, t_final: float | None, saturate: bool = False) -> tuple[float, dict]:
    """Score of one design (see the module docstring). ``saturate`` simulates with the
    actuator clipped at u_max (the constraint then holds by construction and only settling
    and divergence count); otherwise peak |u| above u_max is penalised."""
    nominal, ctrl, scs, tf = _setup(design, plant, scenarios, u_max=u_max, t_final=t_final,
                                    saturate=saturate)
    batch = simulate([s.true_params(nominal) for s in scs], ctrl,
                     np.array([s.x0 for s in scs], float), t_final=tf, dt=dt,
                     disturbance=[SineDisturbance(s.disturbance_amplitude(nominal), s.omega)
                                  for s in scs],
                     stop_on_settle=True)
    settled, t_s = batch["settled"], batch["settling_time_s"]
    settle = np.where(settled, np.nan_to_num(t_s, nan=tf), tf + 5.0)
    score = float(np.mean(settle))
    peak = float(np.max(batch["peak_abs_u"]))
    if u_max is not None and peak > u_max:
        score += 10.0 * (peak / u_max - 1.0)
    score += 20.0 * float(np.sum(batch["diverged"]))
    info = {"settling_times": [None if np.isnan(v) else float(v) for v in t_s],
            "peak_abs_u": peak, "diverged": int(np.sum(batch["diverged"])),
            "saturated_fraction": [float(v) for v in batch["saturated_fraction"]],
            "feasible": bool(np.all(settled) and (u_max is None or peak <= u_max))}
    return score, info


def score_robust(design: FiniteTimeDesign, plant: str, scenarios, robust: RobustSet, *,
                 u_max: float | None, dt: float, t_final: float | None,
                 saturate: bool = False) -> tuple[float, dict]:
    """Robust score of one design over the draws of ``robust`` (see the module docstring)."""
    nominal, ctrl, scs, tf = _setup(design, plant, scenarios, u_max=u_max, t_final=t_final,
                                    saturate=saturate)
    plants = random_plants(nominal, robust.n_plants, spread=robust.spread, seed=robust.seed)
    x0 = np.concatenate([np.tile(np.asarray(s.x0, float), (len(plants), 1)) for s in scs])
    dists = [SineDisturbance(s.disturbance_amplitude(nominal), s.omega) for s in scs
             for _ in plants]
    batch = simulate(plants * len(scs), ctrl, x0, t_final=tf, dt=dt, disturbance=dists,
                     stop_on_settle=True, seeds=robust.seed)
    settled = batch["settled"]
    k, n = int(np.sum(settled)), len(settled)
    low, high = wilson_interval(k, n)
    t_s = batch["settling_time_s"][settled]
    median_ts = float(np.median(t_s)) if k else tf + 5.0
    peak = float(np.max(batch["peak_abs_u"]))
    score = 100.0 * (1.0 - low) + median_ts
    if u_max is not None and peak > u_max:
        score += 10.0 * (peak / u_max - 1.0)
    info = {"settled": k, "runs": n, "diverged": int(np.sum(batch["diverged"])),
            "success_rate": k / n, "wilson_low": low, "wilson_high": high,
            "median_settling_time_s": median_ts if k else None, "peak_abs_u": peak,
            "settling_times": [float(np.median(t_s))] if k else [None],
            "saturated_fraction": [float(np.mean(batch["saturated_fraction"]))],
            "feasible": bool(k == n and (u_max is None or peak <= u_max))}
    return score, info


def score_rig(design: FiniteTimeDesign, plant: str, scenarios, robust: RobustSet, loop, *,
              dt: float, t_final: float | None) -> tuple[float, dict]:
    """Rig score of one design over the draws of ``robust`` in ``loop`` (the module
    docstring): each scenario one batch of the same draws, the rig's spread included."""
    from ..registry import random_factors

    entry = plant_entry(plant)
    nominal, ctrl, scs, tf = _setup(design, plant, scenarios, u_max=None, t_final=t_final,
                                    saturate=False)
    fields = tuple(entry.plant_class(nominal).uncertain_fields)
    factors = random_factors(fields, robust.n_plants, spread=robust.spread, seed=robust.seed)
    ok, res, diverged, clipped = [], [], 0, []
    for sc in scs:
        lr = loop.runs(entry, nominal, factors, range(robust.n_plants), seed=robust.seed,
                       n_total=robust.n_plants, scenario=sc, t_final=tf, dt=dt)
        batch = simulate(lr.plants, ctrl, np.asarray(sc.x0, float), sensor=lr.sensors,
                         elements=lr.elements, observers=lr.observers, t_final=tf, dt=dt,
                         disturbance=SineDisturbance(sc.disturbance_amplitude(nominal),
                                                     sc.omega), seeds=robust.seed)
        b = np.asarray(batch["balanced"], bool)
        q_u = balance_residual_column(batch.columns)
        ok.append(b)
        res.append(np.asarray(batch[q_u], float)[b])
        diverged += int(np.sum(batch["diverged"]))
        clipped.append(float(np.mean(batch["saturated_fraction"])))
    ok, res = np.concatenate(ok), np.concatenate(res)
    k, n = int(ok.sum()), ok.size
    low, high = wilson_interval(k, n)
    median_res = float(np.median(res)) if k else loop.balance_tol
    score = 100.0 * (1.0 - low) + 0.5 * median_res / loop.balance_tol
    info = {"settled": k, "balanced": k, "runs": n, "diverged": diverged,
            "success_rate": k / n, "wilson_low": low, "wilson_high": high,
            "median_residual_q_u": median_res if k else None,
            "median_settling_time_s": None, "settling_times": [None],
            "peak_abs_u": None, "saturated_fraction": clipped, "feasible": bool(k == n)}
    return score, info


def _check_tune_options(scenarios, budget, u_max, saturate) -> None:
    if not scenarios:
        raise ConfigError("scenarios: give at least one scenario")
    if not isinstance(budget, int) or budget < 1:
        raise ConfigError(f"budget: must be an integer >= 1, got {budget!r}")
    if u_max is not None and not (math.isfinite(u_max) and u_max > 0):
        raise ConfigError(f"u_max: must be finite and > 0, got {u_max!r}")
    if saturate and u_max is None:
        raise ConfigError("saturate: needs u_max")


def _check_rig_tune(entry, loop, robust, u_max, saturate) -> None:
    if robust is None:
        raise ConfigError("--loop rig: tune needs --robust (the rig's draws it is tuned on)")
    if u_max is not None or saturate:
        raise ConfigError("--u-max, --saturate: not with --loop rig (the amplifier is the "
                          "rig's limit)")
    loop.check_entry(entry)


def _a_start(plant: str, base, a_factor, robust):
    """(the base design with a fixed a_factor applied, a_factor's start): with "search",
    the largest a_true/a_nom over the robust set's box; a number, that; None, the preset's."""
    if isinstance(a_factor, str):
        if a_factor != "search":
            raise ConfigError(f"a_factor: a number > 0 or 'search', got {a_factor!r}")
        if robust is None:
            raise ConfigError("a_factor: 'search' needs a robust set (--robust)")
        from .robustness import a_ratio_range

        return base, a_ratio_range(plant_entry(plant).params(), robust.spread)[1]
    if a_factor is not None:
        if not (isinstance(a_factor, (int, float)) and math.isfinite(a_factor)
                and a_factor > 0):
            raise ConfigError(f"a_factor: must be finite and > 0, got {a_factor!r}")
        base = base.with_(a_factor=float(a_factor))
    return base, base.a_factor


class _Objective:
    """The search's objective over v = (log lambda, log(spread - 1), log10 Gamma[, log
    a_factor]): each design scored once (Nelder-Mead re-evaluates its start, and the runs
    are deterministic), the budget kept, the best design and every evaluation recorded."""

    def __init__(self, evaluate, base, a0: float, search_a: bool, budget: int, log):
        self.evaluate, self.base, self.a0, self.search_a = evaluate, base, a0, search_a
        self.budget, self.log = budget, log
        self.history: list = []
        self.best: dict = {"score": math.inf}
        self.seen: dict = {}

    def unpack(self, v):
        a = float(np.exp(v[3])) if self.search_a else self.a0
        return float(np.exp(v[0])), float(1.0 + np.exp(v[1])), float(10.0 ** v[2]), a

    def __call__(self, v) -> float:
        key = tuple(np.round(np.asarray(v, float), 12))
        if key in self.seen:
            return self.seen[key]
        if len(self.history) >= self.budget:
            return self.best["score"] + 1.0  # budget spent: stop improving
        lam, spread, gamma, af = self.unpack(v)
        d = design_from_params(lam, spread, gamma, self.base, a_factor=af)
        score, info = self.evaluate(d)
        self.history.append({"lambda": lam, "spread": spread, "gamma": gamma, "a_factor": af,
                             "score": score, **info})
        if self.log:
            self.log(f"[{len(self.history):3d}/{self.budget}] lambda = {lam:.4g}, spread = "
                     f"{spread:.4g}, Gamma = {gamma:.3g}, a_factor = {af:.4g}: score "
                     f"{score:.4g}")
        if score < self.best["score"]:
            self.best.update(score=score, design=d, params={"lambda": lam, "spread": spread,
                                                            "gamma": gamma, "a_factor": af},
                             info=info)
        self.seen[key] = score
        return score


def _start_simplex(v0: np.ndarray, seed: int, search_a: bool) -> np.ndarray:
    """Nelder-Mead's first simplex: v0 and one random step of 0.2-0.5 along each axis (with
    a_factor searched, a step below the worst case it starts at)."""
    rng = np.random.default_rng(seed)
    k = v0.size
    steps = rng.uniform(0.2, 0.5, k) * rng.choice([-1, 1], k)
    if search_a:
        steps[3] = -abs(steps[3]) * 0.4  # a_factor: start at the worst case, step below it
    return np.array([v0] + [v0 + np.diag(steps)[i] for i in range(k)])


def tune(scenarios, *, plant: str = "qube-servo-2", u_max: float | None = None,
         budget: int = 40, seed: int = 0, dt: float = 1e-4, t_final: float | None = None,
         start: tuple[float, float, float] | None = None, saturate: bool = False,
         robust: RobustSet | None = None, a_factor: float | str | None = None,
         a_estimator: float | None = None, log=None, loop=None) -> TuneResult:
    """Search (lambda, spread, Gamma), and with ``a_factor="search"`` also a_factor.

    ``a_factor``: None keeps the preset's value; a number fixes it; ``"search"`` (needs
    ``robust``) adds log(a_factor) to the search, started at the largest ``a_true/a_nom``
    over the robust set's box (:func:`underact.analysis.robustness.a_ratio_range`), the value
    that gives the input leak one sign on the whole set. ``a_estimator`` (1/s) sets the
    design's estimator of a (None: the preset's; 0: off); with it, a_factor is a_hat's start.
    """
    _check_tune_options(scenarios, budget, u_max, saturate)
    entry = plant_entry(plant)
    rig = loop is not None and loop.name == "rig"
    if rig:
        _check_rig_tune(entry, loop, robust, u_max, saturate)
    # on the rig: from the design made for it, where the plant has one
    base_name = "hardware" if rig and entry.hardware_poles is not None else "tuned"
    base = preset_design(base_name, entry)
    if a_estimator is not None:
        base = base.with_(a_estimator=float(a_estimator))  # validated by the design
    search_a = isinstance(a_factor, str)
    base, a0 = _a_start(plant, base, a_factor, robust)
    if rig:
        def evaluate(d):
            return score_rig(d, plant, scenarios, robust, loop, dt=dt, t_final=t_final)
    elif robust is None:
        def evaluate(d):
            return score_design(d, plant, scenarios, u_max=u_max, dt=dt, t_final=t_final,
                                saturate=saturate)
    else:
        def evaluate(d):
            return score_robust(d, plant, scenarios, robust, u_max=u_max, dt=dt,
                                t_final=t_final, saturate=saturate)
    objective = _Objective(evaluate, base, a0, search_a, budget, log)
    history, best = objective.history, objective.best
    lam0, spread0, gamma0 = (preset_start(plant, base_name) if start is None else start)
    if spread0 <= 1:
        raise ConfigError(f"start spread: must be > 1 for the search, got {spread0!r}")
    v0 = np.array([math.log(lam0), math.log(spread0 - 1.0), math.log10(gamma0)]
                  + ([math.log(a0)] if search_a else []))
    objective(v0)
    start_score = history[0]["score"]
    if budget > 1:
        minimize(objective, v0, method="Nelder-Mead",
                 options={"initial_simplex": _start_simplex(v0, seed, search_a),
                          "maxfev": 4 * budget, "xatol": 1e-3, "fatol": 1e-4})
    d = best["design"].with_(name="tuned-search")
    return TuneResult(design=d, score=best["score"], start_score=start_score,
                      params=best["params"], start_params={"lambda": lam0, "spread": spread0,
                                                           "gamma": gamma0, "a_factor": a0},
                      evaluations=len(history), history=history,
                      feasible=bool(best["info"]["feasible"]))
