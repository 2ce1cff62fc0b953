"""A design's robustness explained: the linear analog of the true loop beside Monte Carlo.

For each controller, on the same sampled plants (common random numbers):

* the linearised closed loop of the *true* plant with the controller's law
  (:func:`underact.analysis.robustness.linear_analog_report`: a fractional finite-time law
  through its ``tau = 0`` analog, the input leak included), over the draws and the box's
  vertices, with the parameter direction that breaks it;
* the measured outcome of every draw from each scenario's initial state (the batch engine,
  early exit once settled): settled, diverged, neither (no divergence, not settled in the
  horizon: a limit cycle or a slow tail), the success rate with its Wilson 95 % interval,
  the median settling time of the runs that settled and the peak |u| over the runs that did
  not diverge;
* how well "analog unstable" predicts "diverged" on the first scenario
  (:func:`underact.analysis.robustness.predicts_divergence`).

Success means, in the ideal loop: the run settled (every position inside its band and held
there; see ``underact.observers.standard.Settling``) within the horizon. With ``loop`` a
:class:`~underact.loops.RigLoop` every draw runs in the rig's loop (its spread drawn per run
from the draw's own stream, like ``montecarlo --loop rig``), and success is ``balanced``;
the linear analog stays the continuous loop's (exact state, no amplifier). The plants are drawn with
:func:`underact.registry.random_plants` (each uncertain parameter times an independent
factor uniform in ``[1 - spread, 1 + spread]``), the controller always built on the nominal
plant. The scenario's own perturbation is not applied: the draws replace it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..controllers.files import make_controller
from ..disturbances.sine import SineDisturbance
from ..errors import ConfigError
from ..registry import plant_entry, plant_for
from ..simulation.simulate import simulate
from .robustness import a_ratio_range, linear_analog_report, predicts_divergence
from .stats import wilson_interval

__all__ = ["ScenarioOutcome", "ControllerStudy", "RobustStudy", "robust_study"]


@dataclass(frozen=True)
class ScenarioOutcome:
    """What one controller measured from one scenario's start on every draw."""

    scenario: str
    success: np.ndarray  # settled (ideal loop) or balanced (rig), per draw
    diverged: np.ndarray
    settling_time_s: np.ndarray
    peak_abs_u: np.ndarray
    success_name: str = "settled"
    residual: np.ndarray | None = None  # the rig's balance residual of the pendulum (rad)

    @property
    def n(self) -> int:
        """Number of runs (draws)."""
        return int(self.success.size)

    @property
    def n_success(self) -> int:
        """Number of runs that succeeded (settled within the horizon, or balanced)."""
        return int(np.count_nonzero(self.success))

    @property
    def n_diverged(self) -> int:
        """Number of runs that diverged."""
        return int(np.count_nonzero(self.diverged))

    @property
    def n_neither(self) -> int:
        """Number of runs that neither diverged nor succeeded (a limit cycle or a slow tail)."""
        return self.n - self.n_success - self.n_diverged

    @property
    def success_rate(self) -> float:
        """Fraction of the runs that succeeded."""
        return self.n_success / self.n

    @property
    def wilson(self) -> tuple[float, float]:
        """(low, high) of the Wilson 95 % interval of the success rate."""
        return wilson_interval(self.n_success, self.n)

    @property
    def median_settling_time_s(self) -> float:
        """Median settling time (s) of the runs that succeeded; NaN if none did (and on the
        rig, where the settling time is not measured)."""
        t = self.settling_time_s[self.success]
        return float(np.median(t)) if t.size else math.nan

    @property
    def peak_abs_u_not_diverged(self) -> float:
        """Largest peak |u| over the runs that did not diverge; NaN if all diverged."""
        v = self.peak_abs_u[~self.diverged]
        return float(np.nanmax(v)) if v.size else math.nan

    def settling_time_quantile(self, q: float) -> float:
        """The q-quantile of the settling time over the runs that succeeded (nan: none)."""
        t = self.settling_time_s[self.success]
        return float(np.quantile(t, q)) if t.size else math.nan

    @property
    def median_residual(self) -> float:
        """Median of the rig's balance residual of the pendulum over the runs that have one
        (rad); NaN where it is not measured (the ideal loop)."""
        if self.residual is None or not np.isfinite(self.residual).any():
            return math.nan
        return float(np.nanmedian(self.residual))

    def peak_abs_u_quantile(self, q: float) -> float:
        """The q-quantile of peak |u| over the runs that did not diverge."""
        v = self.peak_abs_u[~self.diverged]
        return float(np.quantile(v, q)) if v.size else math.nan

    def to_dict(self) -> dict:
        """JSON-ready counts, success rate, Wilson interval, median settling time and peak |u|
        (median, 95th percentile and maximum over the runs that did not diverge; None for a
        NaN median settling time or maximum)."""
        lo, hi = self.wilson
        med = self.median_settling_time_s
        peak = self.peak_abs_u_not_diverged
        res = None if math.isnan(self.median_residual) else self.median_residual
        return {"scenario": self.scenario, "runs": self.n, "success": self.success_name,
                self.success_name: self.n_success, "median_residual_q_u": res,
                "diverged": self.n_diverged, "neither": self.n_neither,
                "success_rate": self.success_rate, "wilson_low": lo, "wilson_high": hi,
                "median_settling_time_s": None if math.isnan(med) else med,
                "peak_abs_u_not_diverged": None if math.isnan(peak) else peak,
                "peak_abs_u_median": self.peak_abs_u_quantile(0.5),
                "peak_abs_u_p95": self.peak_abs_u_quantile(0.95)}


@dataclass(frozen=True)
class ControllerStudy:
    """One controller in a :class:`RobustStudy`: its design, the linear analog report on the
    draws (a ``LinearAnalogReport``), the outcome from each scenario (``ScenarioOutcome``) and
    the divergence prediction on the first scenario (a ``DivergencePrediction``)."""

    controller: str
    description: dict
    report: object  # LinearAnalogReport
    outcomes: tuple  # ScenarioOutcome per scenario
    prediction: object  # DivergencePrediction on the first scenario

    def to_dict(self) -> dict:
        """JSON-ready summary; the report's per-plant rows are left out (see
        :meth:`RobustStudy.rows`)."""
        rep = self.report.to_dict()
        rep.pop("plants")  # per-plant rows go to the CSV
        return {"controller": self.controller, "design": self.description,
                "linear_analog": rep, "outcomes": [o.to_dict() for o in self.outcomes],
                "prediction": self.prediction.to_dict()}


@dataclass(frozen=True)
class RobustStudy:
    """The result of :func:`robust_study`: the uncertainty set (``spread``, ``n_plants`` draws
    from ``seed``), the scenarios, horizon ``t_final`` and step ``dt`` (s), the range of
    ``a_true/a_nom`` over the box, and one :class:`ControllerStudy` per controller."""

    plant: str
    spread: float
    n_plants: int
    seed: int
    scenarios: tuple
    t_final: float
    dt: float
    a_ratio_box: tuple
    studies: tuple
    extra: dict = field(default_factory=dict)
    loop: dict = field(default_factory=lambda: {"name": "ideal"})

    @property
    def success_name(self) -> str:
        """The loop's success: ``balanced`` on the rig, ``settled`` in the ideal loop."""
        return "balanced" if self.loop.get("name") == "rig" else "settled"

    def to_dict(self) -> dict:
        """JSON-ready summary of the study: the uncertainty set and each controller's."""
        return {"plant": self.plant, "uncertainty": {
                    "spread": self.spread, "n_plants": self.n_plants, "seed": self.seed,
                    "distribution": "uniform factor per uncertain parameter, independent"},
                "scenarios": list(self.scenarios), "t_final": self.t_final, "dt": self.dt,
                "a_ratio_box": list(self.a_ratio_box),
                "loop": self.loop,
                "success": ("balanced: |q_u| < the rig's tolerance over the last second"
                            if self.success_name == "balanced" else
                            "settled within the horizon (every position in its band, held)"),
                "controllers": [s.to_dict() for s in self.studies]}

    def rows(self) -> list[dict]:
        """One row per (controller, draw): factors, a ratio, abscissa and each outcome."""
        out = []
        for s in self.studies:
            r = s.report
            for i in range(r.n_plants):
                row = {"controller": s.controller, "draw": i, "a_ratio": float(r.a_ratio[i]),
                       "abscissa": float(r.abscissa[i])}
                row |= {f"factor_{f}": float(r.factors[i, j]) for j, f in enumerate(r.fields)}
                for o in s.outcomes:
                    row[f"{o.scenario}_outcome"] = ("diverged" if o.diverged[i] else
                                                    o.success_name if o.success[i] else "neither")
                    t = o.settling_time_s[i]
                    row[f"{o.scenario}_settling_time_s"] = float(t) if o.success[i] else math.nan
                    if o.residual is not None:
                        row[f"{o.scenario}_balance_residual_q_u"] = float(o.residual[i])
                out.append(row)
        return out

    def describe(self) -> str:
        """A text table for a person: per controller its analog verdicts, worst vertex and
        breaking direction, and per scenario the outcomes; then how well "analog unstable"
        predicted "diverged" from the first scenario."""
        success = self.success_name
        rig = success == "balanced"
        where = ", in the rig loop with its spread" if rig else ""
        lines = [f"{self.plant}: {self.n_plants} plants, every uncertain parameter uniform in "
                 f"+-{100 * self.spread:g} % (seed {self.seed}){where}; a_true/a_nom over the box "
                 f"{self.a_ratio_box[0]:.3f} .. {self.a_ratio_box[1]:.3f}"]
        head = ["controller", "a_factor (start)", "analog unstable", "worst vertex (1/s)",
                "breaking direction"]
        for sc in self.scenarios:
            head += [f"{sc}: {success} (95 % CI)", "div", "neither",
                     "median residual |q_u|" if rig else "median t_s (s)",
                     "peak |u| median / p95"]
        rows = []
        for s in self.studies:
            r = s.report
            g = r.gradient_at_worst_vertex
            top = max(g, key=lambda k: abs(g[k])) if g else "-"
            af = s.description.get("a_factor")
            a_txt = "-" if af is None else f"{af:.3g}"
            if s.description.get("a_estimator"):
                a_txt += " (adapted)"
            row = [s.controller, a_txt,
                   f"{r.n_unstable}/{r.n_plants}", f"{r.worst_vertex_abscissa:+.3g}",
                   f"{top} {'up' if g.get(top, 0) > 0 else 'down'} "
                   f"(cos with a: {r.gradient_alignment_with_a:+.2f})"]
            for o in s.outcomes:
                lo, hi = o.wilson
                med = o.median_residual if rig else o.median_settling_time_s
                row += [f"{o.n_success}/{o.n} ({100 * lo:.1f}-{100 * hi:.1f} %)",
                        str(o.n_diverged), str(o.n_neither),
                        "-" if math.isnan(med) else f"{med:.2g}" if rig else f"{med:.3f}",
                        "-" if o.n_diverged == o.n else
                        f"{o.peak_abs_u_quantile(0.5):.3g} / {o.peak_abs_u_quantile(0.95):.3g}"]
            rows.append(row)
        widths = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=True)]
        fmt = "  ".join(f"{{:<{w}}}" for w in widths)
        lines += [fmt.format(*head), fmt.format(*("-" * w for w in widths))]
        lines += [fmt.format(*r) for r in rows]
        first = self.scenarios[0]
        for s in self.studies:
            p = s.prediction
            lines.append(f"{s.controller}: analog unstable -> diverged from {first}: "
                         f"{p.count('unstable', 'diverged')}/{p.n_diverged} diverged runs "
                         f"predicted, {p.count('unstable', 'settled')} {success} runs had an "
                         f"unstable analog")
        lines.append("worst vertex: spectral abscissa of the linearised true loop at the "
                     "worst corner of the box (< 0: stable); breaking direction: the "
                     "parameter whose increase or decrease moves it most, and the cosine "
                     "of that gradient with the direction that raises a_true")
        return "\n".join(lines)


def _describe_controller(ctrl) -> dict:
    from ..controllers.wrapped import unwrap

    base = unwrap(ctrl)[0]
    d = {"name": getattr(base, "name", type(base).__name__),
         "kind": getattr(base, "kind", type(base).__name__)}
    design = getattr(base, "design", None)
    if design is not None and hasattr(design, "a_factor"):
        d["a_factor"] = float(design.a_factor)
        d["a_estimator"] = float(getattr(design, "a_estimator", 0.0))
        d["beta"] = list(design.beta)
        d["tau"] = design.tau
    return d


def robust_study(plant: str, controllers, scenarios, *, spread: float = 0.2,
                 n_plants: int = 300, seed: int = 1, t_final: float | None = None,
                 dt: float = 1e-4, progress=None, loop=None) -> RobustStudy:
    """The linear analog and the Monte Carlo outcome of each controller on the same draws.

    Parameters
    ----------
    plant : str
        A registered plant (``underact list``).
    controllers : list of str
        Controller names or design files (``.toml``), built on the nominal plant.
    scenarios : list of str
        Scenarios whose initial state (and disturbance) each draw starts from; the first one
        is the one the divergence prediction is checked on.
    spread, n_plants, seed
        The uncertainty set: ``n_plants`` draws at ``+-spread`` from ``seed``.
    t_final : float, optional
        Horizon (s); the longest scenario's by default.
    loop : None, an ideal loop or a :class:`~underact.loops.RigLoop`
        Where the runs are measured (the module docstring).
    """
    from ..loops import IdealLoop
    from ..observers.rig import balance_residual_column
    from ..registry import random_factors

    loop = IdealLoop() if loop is None else loop
    rig = loop.name == "rig"
    if not controllers:
        raise ConfigError("controller: give at least one controller")
    if not scenarios:
        raise ConfigError("scenario: give at least one scenario")
    if not (isinstance(n_plants, int) and n_plants >= 1):
        raise ConfigError(f"plants: must be an integer >= 1, got {n_plants!r}")
    entry = plant_entry(plant)
    scs = [entry.scenario(s) for s in scenarios]
    nominal = entry.params()
    built = [make_controller(c, plant, nominal) for c in controllers]  # fail before running
    tf = float(t_final) if t_final is not None else max(s.t_final for s in scs)
    fields = plant_for(nominal).uncertain_fields
    factors = random_factors(tuple(fields), n_plants, spread=spread, seed=seed)
    draws = [nominal.perturbed(**f) for f in factors]  # as random_plants
    if rig:
        loop.check_entry(entry)
    studies = []
    for name, ctrl in zip(controllers, built, strict=True):
        if progress:
            progress(f"{name}: linear analog on {n_plants} plants and the box")
        report = linear_analog_report(nominal, ctrl, draws, spread=spread)
        outcomes = []
        for sc in scs:
            if progress:
                progress(f"{name}: {n_plants} runs from {sc.name}")
            x0 = np.tile(np.asarray(sc.x0, float), (n_plants, 1))
            dist = SineDisturbance(sc.disturbance_amplitude(nominal), sc.omega)
            lr = loop.runs(entry, nominal, factors, range(n_plants), seed=seed,
                           n_total=n_plants, scenario=sc, t_final=tf, dt=dt)
            t = simulate(lr.plants, ctrl, x0, t_final=tf, dt=dt, stop_on_settle=not rig,
                         disturbance=[dist] * n_plants, seeds=seed, sensor=lr.sensors,
                         elements=lr.elements, observers=lr.observers)
            dv = np.asarray(t["diverged"], bool)
            col = balance_residual_column(list(t.to_pandas().columns)) if rig else None
            outcomes.append(ScenarioOutcome(
                scenario=sc.name, success=np.asarray(t[loop.success], bool) & ~dv,
                diverged=dv, success_name=loop.success,
                settling_time_s=(np.full(n_plants, math.nan) if rig
                                 else np.asarray(t["settling_time_s"], float)),
                peak_abs_u=np.asarray(t["peak_abs_u"], float),
                residual=np.asarray(t[col], float) if col else None))
        table0 = {"diverged": outcomes[0].diverged, "settled": outcomes[0].success}
        studies.append(ControllerStudy(controller=name, description=_describe_controller(ctrl),
                                       report=report, outcomes=tuple(outcomes),
                                       prediction=predicts_divergence(report, table0)))
    return RobustStudy(plant=plant, spread=float(spread), n_plants=n_plants, seed=seed,
                       scenarios=tuple(s.name for s in scs), t_final=tf, dt=dt,
                       a_ratio_box=a_ratio_range(nominal, spread), studies=tuple(studies),
                       loop=loop.to_dict())


def plot_study(study: RobustStudy, path) -> None:
    """Spectral abscissa of the linearised true loop against a_true/a_nom, one panel per
    controller, each draw coloured by its measured outcome from the first scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = len(study.studies)
    fig, axes = plt.subplots(1, k, figsize=(3.6 * k + 0.6, 3.8), sharey=True, squeeze=False)
    success = study.success_name
    colors = {success: "tab:green", "neither": "tab:orange", "diverged": "tab:red"}
    sc = study.scenarios[0]
    for ax, s in zip(axes[0], study.studies, strict=True):
        r, o = s.report, s.outcomes[0]
        kind = np.where(o.diverged, "diverged", np.where(o.success, success, "neither"))
        for lab, col in colors.items():
            m = kind == lab
            if np.any(m):
                ax.scatter(r.a_ratio[m], r.abscissa[m], s=9, color=col,
                           label=f"{lab} ({int(m.sum())})")
        ax.axhline(0.0, color="k", lw=0.8)
        af = s.description.get("a_factor")
        if af is not None:
            what = ("a_hat(0)/a_nom" if s.description.get("a_estimator") else "a_factor")
            ax.axvline(af, color="tab:blue", lw=0.8, ls="--", label=f"{what} {af:.3g}")
        ax.set_yscale("symlog", linthresh=1.0, linscale=0.6)
        ax.set_title(s.controller, fontsize=10)
        ax.set_xlabel("a_true / a_nom")
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    lo = min(float(np.min(s.report.abscissa)) for s in study.studies)
    hi = max(float(np.max(s.report.abscissa)) for s in study.studies)
    ticks = [t for t in (-300, -100, -30, -10, -3, -1, 0, 1, 3, 10, 30, 100, 300)
             if lo * 1.5 - 1 <= t <= max(hi, 0.0) * 1.5 + 1]
    ax0 = axes[0][0]
    ax0.set_yticks(ticks)
    ax0.set_yticklabels([f"{t:g}" for t in ticks])
    ax0.set_ylabel("max Re(eig), linearised true loop (1/s)")
    fig.suptitle(f"{study.plant}: {study.n_plants} plants at +-{100 * study.spread:g} %, "
                 f"outcome from {sc}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
