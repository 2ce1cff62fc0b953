"""Adaptive RBFNN finite-time controller, eq. (14), (28), (51), (55) (docs/controller.md).

On a normal-form chain of length n the controller runs on the scaled
coordinates ``w_1 = z_1``, ``w_{i+1} = a_1 ... a_i z_{i+1}`` (chain scaling to
unit gain, docs/controller.md; the paper has no scaling, a_i = 1):

    e_1 = w_1,   e_k = spow(w_k, 1/q_k) + beta_{k-1}^{1/q_k} e_{k-1}          (eq. 14, 28)
    u   = -sign(phi_n) (beta_n g_beta + Theta^T varpi_bar(z) g_theta) spow(e_n, q_{n+1})   (51)
    Theta'  = Gamma (varpi_bar(z) |e_n|^{2S} - leak Theta)                    (55)

with ``g_beta = g_theta = 1/(a_1...a_{n-1} phi_min)`` in the repaired design and
``g_beta = 1, g_theta = 1/phi_min`` in the printed one (where beta_n = n rho/phi_min
already contains phi_min). The printed (55) reads ``e_n^{q_{n+1}}``; the proof needs
Theta' >= 0 and every term of V' has degree 2S, so the default is |e_n|^{2S}
(docs/controller.md); ``adaptive_law="literal"`` gives the literal reading.
``leak > 0`` is sigma-modification (Ioannou & Kokotovic), a remedy for drift,
off by default (a deviation from the paper).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ConfigError, check_fields
from ..networks.rbf import RBFNetwork, grid_scratch_size, rbf_weighted_nb
from ..normal_forms.shape_variable import chain_coefficients, input_gain
from ..parts import STATUS_CONTROLLER, Hooks, hook, layout, pack_values, uniform
from ..powers import homogeneous_exponents, spow_nb
from ..registry import register_kind
from .base import ControllerBase
from .design import check_hurwitz

__all__ = ["FiniteTimeDesign", "FiniteTimeGains", "FiniteTimeController", "ADAPTIVE_LAWS",
           "STATUS_THETA_OVERFLOW", "unactuated_row"]

ADAPTIVE_LAWS = ("abs-2s", "literal")


@dataclass(frozen=True, slots=True)
class FiniteTimeDesign:
    """Everything that defines a finite-time controller, independent of the plant's truth."""

    name: str
    beta: tuple  # beta_1..beta_n (> 0)
    gamma: float  # adaptive gain Gamma (scalar times identity), >= 0
    rbf: RBFNetwork = field(default_factory=RBFNetwork.grid)
    tau: float | None = None  # degree of homogeneity; None = the paper's -2/(4n+1)
    chain_scaling: bool = True  # scale the chain to unit gain (docs/controller.md)
    adaptive_law: str = "abs-2s"  # "abs-2s" (default) or "literal" reading of (55)
    leak: float = 0.0  # sigma-modification rate (1/s); 0 = the paper's law
    phi_min: float | None = None  # lower bound on |phi_n|; None = nominal |phi_n(0)|
    theta_hat_max: float = 1e12  # |Theta_hat| beyond this counts as overflow (divergence)
    # the normal form's constant a of eq. (7) is taken as a_factor times the nominal plant's
    # (1 = the paper's). A deviation for robustness: a_factor above the largest a_true/a_nom of
    # an uncertainty set gives the input leak into z_2' one sign on the whole set
    # (docs/robustness.md)
    a_factor: float = 1.0
    # adapting a (a deviation from the paper, off by default; docs/robustness.md): the
    # bandwidth (1/s) of the filters of a least-squares estimator of a from the unactuated
    # row, 0 = off; the prior's weight; the projection interval of a_hat as factors of a_nom
    a_estimator: float = 0.0
    a_estimator_prior: float = 0.01
    a_bounds: tuple = (0.5, 2.0)
    # forgetting (1/s) of the estimator's least squares: R' = phi phi^T - f (R - prior I),
    # b' = phi r - f (b - b(0)), so that old data (a disturbance's push) fades and, at rest,
    # a_hat relaxes to its start; 0 = unlimited memory (the default)
    a_forgetting: float = 0.0

    def __post_init__(self) -> None:  # noqa: C901 (a flat list of independent field checks)
        b = np.asarray(self.beta, dtype=np.float64)
        if b.ndim != 1 or b.size < 1 or not np.all(np.isfinite(b)) or np.any(b <= 0):
            raise ConfigError(f"beta: every gain must be finite and > 0, got {self.beta!r}")
        object.__setattr__(self, "beta", tuple(float(v) for v in b))
        if not (math.isfinite(self.gamma) and self.gamma >= 0):
            raise ConfigError(f"gamma: must be finite and >= 0, got {self.gamma!r}")
        if self.adaptive_law not in ADAPTIVE_LAWS:
            raise ConfigError(f"adaptive_law: must be one of {ADAPTIVE_LAWS}, "
                              f"got {self.adaptive_law!r}")
        if not (math.isfinite(self.leak) and self.leak >= 0):
            raise ConfigError(f"leak: must be finite and >= 0, got {self.leak!r}")
        if self.phi_min is not None and not (math.isfinite(self.phi_min) and self.phi_min > 0):
            raise ConfigError(f"phi_min: must be finite and > 0, got {self.phi_min!r}")
        n = b.size
        if self.tau is not None and not (-1.0 / n < float(self.tau) <= 0.0):
            raise ConfigError(f"tau: must lie in (-1/n, 0] = (-{1 / n:g}, 0] for n = {n}, "
                              f"got {self.tau!r}")
        if self.rbf.n_inputs != n:
            raise ConfigError(f"rbf: network has {self.rbf.n_inputs} inputs, the design's chain "
                              f"has n = {n} (len(beta))")
        if not (math.isfinite(self.a_factor) and self.a_factor > 0):
            raise ConfigError(f"a_factor: must be finite and > 0, got {self.a_factor!r}")
        if not (math.isfinite(self.a_estimator) and self.a_estimator >= 0):
            raise ConfigError(f"a_estimator: must be finite and >= 0 (1/s), got "
                              f"{self.a_estimator!r}")
        if not (math.isfinite(self.a_estimator_prior) and self.a_estimator_prior > 0):
            raise ConfigError(f"a_estimator_prior: must be finite and > 0, got "
                              f"{self.a_estimator_prior!r}")
        if not (math.isfinite(self.a_forgetting) and self.a_forgetting >= 0):
            raise ConfigError(f"a_forgetting: must be finite and >= 0 (1/s), got "
                              f"{self.a_forgetting!r}")
        ab = tuple(float(v) for v in self.a_bounds)
        if not (len(ab) == 2 and all(math.isfinite(v) for v in ab) and 0 < ab[0] < ab[1]):
            raise ConfigError(f"a_bounds: must be two finite factors 0 < low < high, got "
                              f"{self.a_bounds!r}")
        object.__setattr__(self, "a_bounds", ab)
        if not (self.theta_hat_max > 0):
            raise ConfigError(f"theta_hat_max: must be > 0, got {self.theta_hat_max!r}")

    @property
    def n(self) -> int:
        """Chain length n: the number of gains beta."""
        return len(self.beta)

    @property
    def exponents(self) -> np.ndarray:
        """q_1..q_{n+1} (eq. 14)."""
        return homogeneous_exponents(self.n, self.tau)

    @property
    def S(self) -> float:
        """S = q_2 ((4n-1)/(4n+1) for the paper's tau), the degree in eq. (16), (55)."""
        return float(self.exponents[1])

    def with_(self, **changes) -> FiniteTimeDesign:
        """A copy with the given fields changed (checked again, like a new design)."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """Every field as plain values (the RBF network's included): what :meth:`from_dict`
        reads."""
        return {
            "name": self.name, "beta": list(self.beta), "gamma": self.gamma,
            "tau": self.tau, "chain_scaling": self.chain_scaling,
            "adaptive_law": self.adaptive_law, "leak": self.leak, "phi_min": self.phi_min,
            "theta_hat_max": self.theta_hat_max, "a_factor": self.a_factor,
            "a_estimator": self.a_estimator, "a_estimator_prior": self.a_estimator_prior,
            "a_bounds": list(self.a_bounds), "a_forgetting": self.a_forgetting,
            "rbf": self.rbf.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> FiniteTimeDesign:
        """A design from its :meth:`to_dict` (a design file's [controller] table); a missing,
        unknown or ill-typed field is a ConfigError that names it."""
        from dataclasses import fields

        names = tuple(f.name for f in fields(cls))
        d = dict(check_fields(d, what="finite-time controller", required=("name", "beta", "gamma"),
                              allowed=("kind",) + names))
        try:
            return cls._from_checked(d)
        except (TypeError, ValueError, KeyError) as exc:
            raise ConfigError(f"finite-time controller: malformed field ({exc})") from None

    @classmethod
    def _from_checked(cls, d: dict) -> FiniteTimeDesign:
        rbf = d.pop("rbf", None)
        d.pop("kind", None)
        if not isinstance(d["beta"], (list, tuple)):
            raise ConfigError(f"finite-time controller beta: expected a list of numbers, got "
                              f"{d['beta']!r}")
        if isinstance(d["gamma"], bool) or not isinstance(d["gamma"], (int, float)):
            raise ConfigError(f"finite-time controller gamma: expected a number, got "
                              f"{d['gamma']!r}")
        if rbf is not None:
            check_fields(rbf, what="finite-time controller rbf", required=("sigma", "input_scale"),
                         allowed=("sigma", "input_scale", "levels", "centers"))
            levels = rbf.get("levels")
            if "centers" not in rbf:
                if levels is None:
                    raise ConfigError("rbf: give centers or levels")
                rbf = RBFNetwork.grid(len(rbf["input_scale"]), levels=tuple(levels),
                                      sigma=float(rbf["sigma"]),
                                      input_scale=tuple(rbf["input_scale"]))
            else:
                rbf = RBFNetwork(centers=tuple(map(tuple, rbf["centers"])),
                                 sigma=float(rbf["sigma"]), input_scale=tuple(rbf["input_scale"]),
                                 levels=None if levels is None else tuple(levels))
            d["rbf"] = rbf
        d["beta"] = tuple(d["beta"])
        if "a_bounds" in d:
            d["a_bounds"] = tuple(d["a_bounds"])
        return cls(**d)


class FiniteTimeGains:
    """The constants a finite-time design takes on a chain: scaling, exponents, gains.

    Parameters
    ----------
    design : FiniteTimeDesign
    chain_coeffs : array (n-1,)
        a_1..a_{n-1} of the linearised chain z_i' ~ a_i z_{i+1}; taken as 1 when
        ``design.chain_scaling`` is False (the printed design).
    phi_n_sign : float
        sign of the input gain phi_n on the operating region (Assumption 2).
    phi_min : float
        lower bound on |phi_n| (Assumption 2, Remark 3).
    """

    def __init__(self, design: FiniteTimeDesign, chain_coeffs, phi_n_sign: float,
                 phi_min: float, *, warn: bool = True):
        self.design = design
        n = design.n
        a = np.ones(n - 1) if not design.chain_scaling else np.asarray(chain_coeffs, float)
        if a.shape != (n - 1,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ConfigError(f"chain_coeffs: need {n - 1} finite positive values, got {a}")
        if phi_n_sign not in (-1.0, 1.0):
            raise ConfigError(f"phi_n_sign: must be +1 or -1, got {phi_n_sign!r}")
        if not (math.isfinite(phi_min) and phi_min > 0):
            raise ConfigError(f"phi_min: must be finite and > 0, got {phi_min!r}")
        self.chain_coeffs = a
        self.scale = np.concatenate([[1.0], np.cumprod(a)])  # w = scale * z
        self.phi_n_sign = float(phi_n_sign)
        self.phi_min = float(phi_min)
        self.q = design.exponents
        self.beta = np.asarray(design.beta)
        # beta_{k-1}^{1/q_k}, k = 2..n (eq. 14): constant, computed once
        self.beta_pow = np.concatenate([[0.0], self.beta[:-1] ** (1.0 / self.q[1:n])])
        total = float(np.prod(a))
        if design.chain_scaling:
            self.g_beta = 1.0 / (total * self.phi_min)
            self.g_theta = 1.0 / (total * self.phi_min)
        else:  # printed design: beta_n = n rho / phi_min already (eq. 51)
            self.g_beta = 1.0
            self.g_theta = 1.0 / self.phi_min
        self.hurwitz = check_hurwitz(self.beta, warn=warn, label=f"design {design.name!r}")

    @property
    def n(self) -> int:
        """Chain length n of the design."""
        return self.design.n


# --- the law, written once (compiled) -----------------------------------------------------------
# Packed layout: a header of scalars, then the arrays in this order.
_H = layout("FiniteTime", ("sign", "beta_n_gain", "g_theta", "two_s", "literal", "leak",
                           "gamma", "theta_max", "n", "n_nodes", "n_levels", "inv_sigma2",
                           # the estimator of a (a_estimator > 0): bandwidth, the normal
                           # form's a, the nominal row (a, gravity, centrifugal, damping),
                           # the scale of the gravity and centrifugal unknowns, a_hat's
                           # interval, the scratch offset of the corrected z
                           "lam_f", "a_nf", "a0", "g0", "k0", "d0", "s_g", "s_k", "a_lo",
                           "a_hi", "o_zc", "forget", "r0", "b0"))
N_ESTIMATOR = 26  # filters (5) and exp(-lam t) (1), R (4 x 4), b (4)
N_UNKNOWN = 4  # a, g0, k0 and the filters' start (see _estimate_a)
_HS = len(_H)
STATUS_THETA_OVERFLOW = STATUS_CONTROLLER  # |Theta_hat| beyond theta_hat_max


@hook
def _estimate_a(z, w, p, dw, o, work, sn, cs):  # noqa: C901, PLR0912 (a compiled hook: one function, one piece of machine code)
    """a_hat from the unactuated row, least squares over all data so far; writes w' at o.

    For the shape-variable class the unactuated row divided by m_au/cos(q_u) reads
    ``c q_a'' + a q_u'' - g0 s - k0 s c q_a'^2 + d0 q_u' = 0`` (s, c of q_u; rotary pendulum:
    g0 = g/L, k0 = K/(m l L); cart-pole: g0 = g, k0 = 0). Filtered by H = lam/(s + lam), no
    accelerations are needed: H[x'] = lam (x - H[x]) - lam exp(-lam t) x(0). The start's
    term is one more unknown (its coefficient collects a q_u'(0) + c q_a'(0)), so a run that
    starts moving is not biased. The row is then linear in (a, g, k, c0):
    ``Y = -a H[q_u''] + g H[s] + k H[s c q_a'^2] + c0 lam exp(-lam t) - d0 H[q_u']``.
    Unknowns relative to the nominal row, theta = theta0 + S delta; R' = phi phi^T,
    b' = phi r, delta = R^-1 b (Gaussian elimination in ``work``, 24 values) with
    R(0) = prior I and b(0) = prior delta_prior (the controller's initial state).
    ``sn``, ``cs``: sin and cos of q_u = z_3, which the law needs too (computed once).
    """
    lam = p[_H.lam_f]
    a_nf = p[_H.a_nf]
    qud = z[3]
    qad = z[1] - a_nf * qud / cs
    fu = w[o]
    fc = w[o + 1]
    fx = w[o + 2]
    fs = w[o + 3]
    fk = w[o + 4]
    fe = w[o + 5]
    cq = cs * qad
    dw[o] = lam * (qud - fu)
    dw[o + 1] = lam * (cq - fc)
    dw[o + 2] = lam * (sn * qud * qad - fx)
    dw[o + 3] = lam * (sn - fs)
    dw[o + 4] = lam * (sn * cs * qad * qad - fk)
    dw[o + 5] = -lam * fe  # exp(-lam t)
    y = lam * (cq - fc) + fx
    psi_a = -lam * (qud - fu)
    r = y - (psi_a * p[_H.a0] + fs * p[_H.g0] + fk * p[_H.k0] - fu * p[_H.d0])
    work[0] = psi_a * p[_H.a0]
    work[1] = fs * p[_H.s_g]
    work[2] = fk * p[_H.s_k]
    work[3] = lam * fe * p[_H.a0]  # the start's term, scaled like a's (delta_3 in rad/s)
    oR = o + 6
    ob = oR + 16
    for i in range(4):
        for j in range(4):
            dw[oR + 4 * i + j] = work[i] * work[j]
        dw[ob + i] = work[i] * r
    fg = p[_H.forget]
    if fg != 0.0:  # forgetting towards the start: R -> prior I, b -> b(0)
        r0 = p[_H.r0]
        for i in range(4):
            for j in range(4):
                dw[oR + 4 * i + j] -= fg * (w[oR + 4 * i + j] - (r0 if i == j else 0.0))
        dw[ob] -= fg * (w[ob] - p[_H.b0])
        for i in range(1, 4):
            dw[ob + i] -= fg * w[ob + i]
    # delta = R^-1 b: Gaussian elimination with partial pivoting on [R | b] in work[4:24]
    m = 4
    for i in range(4):
        for j in range(4):
            work[m + 5 * i + j] = w[oR + 4 * i + j]
        work[m + 5 * i + 4] = w[ob + i]
    for c in range(4):
        piv = c
        for i in range(c + 1, 4):
            if abs(work[m + 5 * i + c]) > abs(work[m + 5 * piv + c]):
                piv = i
        if not abs(work[m + 5 * piv + c]) > 0.0:  # only a hand-made state gets here
            return p[_H.a_nf]
        if piv != c:
            for j in range(5):
                tmp = work[m + 5 * c + j]
                work[m + 5 * c + j] = work[m + 5 * piv + j]
                work[m + 5 * piv + j] = tmp
        for i in range(c + 1, 4):
            f = work[m + 5 * i + c] / work[m + 5 * c + c]
            for j in range(c, 5):
                work[m + 5 * i + j] -= f * work[m + 5 * c + j]
    for i in range(3, -1, -1):  # back substitution; delta_i lands in column 4
        acc = work[m + 5 * i + 4]
        for j in range(i + 1, 4):
            acc -= work[m + 5 * i + j] * work[m + 5 * j + 4]
        work[m + 5 * i + 4] = acc / work[m + 5 * i + i]
    a_hat = p[_H.a0] * (1.0 + work[m + 4])
    return min(max(a_hat, p[_H.a_lo]), p[_H.a_hi])


@hook
def _law(t, x, z, w, p, dw, scratch):
    """u of eq. (51) and Theta_hat' of eq. (55) on the scaled chain w = scale * z (eq. 14)."""
    n = int(p[_H.n])
    m1 = uniform(int(p[_H.n_nodes])) + 1  # structural sizes: one value per block of runs
    nlev = uniform(int(p[_H.n_levels]))
    ozc = int(p[_H.o_zc])
    for i in range(n):
        scratch[ozc + i] = z[i]
    if p[_H.lam_f] > 0.0:  # adapting a: z_1, z_2 of eq. (7) with a_hat instead of a_nf
        sn = math.sin(z[2])
        cs = math.cos(z[2])
        a_hat = _estimate_a(z, w, p, dw, m1, scratch[ozc + n:], sn, cs)
        da = a_hat - p[_H.a_nf]
        scratch[ozc] = z[0] + da * math.atanh(sn)
        scratch[ozc + 1] = z[1] + da * z[3] / cs
    zc = scratch[ozc:ozc + n]
    # p[o:] = scale (n), 1/q_1..1/q_n and q_{n+1} (n + 1), beta_pow (n), inv_scale (n),
    # then a grid's levels with their step and ratio (RBFNetwork.packed_levels), or the
    # centres (read only without a grid, where nlev = 0)
    o = _HS
    oq = o + n
    ob = oq + n + 1
    # errors of eq. (14): e_1 = w_1, e_k = spow(w_k, 1/q_k) + beta_{k-1}^{1/q_k} e_{k-1}
    e = zc[0] * p[o]
    for k in range(1, n):
        e = spow_nb(zc[k] * p[o + k], p[oq + k]) + p[ob + k] * e
    q_n1 = p[oq + n]
    # spow(e_n, q_{n+1}) and |e_n|^{2S} share one logarithm
    ae = abs(e)
    if ae > 0.0:
        log_e = math.log(ae)
        v = math.exp(q_n1 * log_e)
        if e < 0.0:
            v = -v
        if p[_H.literal] == 0.0:  # eq. (55) as |e_n|^{2S} (default; the proof needs >= 0)
            drive = math.exp(p[_H.two_s] * log_e)
        else:  # the printed reading e_n^{q_{n+1}}
            drive = v
    else:
        v = 0.0
        drive = 0.0
    # Theta_hat^T varpi_bar (eq. 12) and Theta_hat' = gamma (drive varpi_bar - leak Theta_hat)
    # of eq. (55) in one pass over the features (eq. 13); the leak (sigma-modification) is a
    # deviation from the paper, 0 by default
    g = p[_H.gamma]
    th = rbf_weighted_nb(zc, p, ob + n, ob + 2 * n, nlev, ob + 2 * n + nlev, m1 - 1,
                         p[_H.inv_sigma2], scratch, 0, w, g * drive, -(g * p[_H.leak]), dw)
    return -p[_H.sign] * (p[_H.beta_n_gain] + th * p[_H.g_theta]) * v  # (eq. 51)


@hook
def _check(w, p):
    """|Theta_hat| > theta_max: the weights ran away (a status, the run stops)."""
    th2 = 0.0
    for i in range(int(p[_H.n_nodes]) + 1):
        th2 += w[i] * w[i]
    if math.sqrt(th2) > p[_H.theta_max]:
        return STATUS_THETA_OVERFLOW
    return 0


def unactuated_row(plant, nf, n_samples: int = 64, seed: int = 0) -> tuple:
    """(a, g, k, d) of the unactuated row ``c q_a'' + a q_u'' - g s - k s c q_a'^2 + d q_u'
    = 0`` of ``plant`` (divided by m_au/cos q_u), fitted by least squares on sampled states.

    The row must have this form (the shape-variable class of docs/normal_form.md with gravity
    ~ sin q_u, a centrifugal term ~ s c q_a'^2 and viscous damping); otherwise a ConfigError
    names the residual. ``a`` must agree with the plant's own normal-form constant.
    """
    if not hasattr(nf, "unactuated") or not hasattr(nf, "a"):
        raise ConfigError(f"a_estimator: needs a shape-variable normal form with a constant a, "
                          f"got {type(nf).__name__}")
    rng = np.random.default_rng(seed)
    x = np.zeros((n_samples, plant.n_states))
    ia, iu = nf.actuated, nf.unactuated
    x[:, iu] = rng.uniform(-1.2, 1.2, n_samples)
    x[:, iu + 1] = rng.uniform(-3.0, 3.0, n_samples)
    x[:, ia] = rng.uniform(-1.0, 1.0, n_samples)
    x[:, ia + 1] = rng.uniform(-3.0, 3.0, n_samples)
    xd = plant.dynamics(0.0, x, np.zeros(n_samples))
    sn, cs = np.sin(x[:, iu]), np.cos(x[:, iu])
    y = cs * xd[:, ia + 1]
    A = np.column_stack([-xd[:, iu + 1], sn, sn * cs * x[:, ia + 1] ** 2, -x[:, iu + 1]])
    theta, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = float(np.max(np.abs(A @ theta - y)) / max(np.max(np.abs(y)), 1e-300))
    if res > 1e-8:
        raise ConfigError(f"a_estimator: the plant's unactuated row is not of the form "
                          f"c q_a'' + a q_u'' - g sin q_u - k s c q_a'^2 + d q_u' = 0 "
                          f"(relative residual {res:.2g}); a cannot be adapted for it")
    a = float(theta[0])
    if abs(a - plant.normal_form().a) > 1e-6 * a:  # nf may be built on a_factor x a
        raise ConfigError(f"a_estimator: the fitted row gives a = {a:.6g}, the plant's normal "
                          f"form a = {plant.normal_form().a:.6g}")
    return a, float(theta[1]), float(theta[2]), float(theta[3])


@register_kind
class FiniteTimeController(ControllerBase):
    """The adaptive RBFNN finite-time controller on a plant's normal form.

    Built from a design and the *nominal* plant (parameters or plant object): z from the
    nominal normal form, chain scaling from its linearisation, sign(phi_n) and phi_min
    (Assumption 2) from its input gain at the origin. Its state is Theta_hat (eq. 55).
    """

    hooks = Hooks("controller", {"law": _law, "check": _check})
    kind = "finite-time"

    def __init__(self, design: FiniteTimeDesign, nominal, *, warn: bool = True):
        super().__init__(nominal, design.name)
        if design.a_factor != 1.0:
            scaled = getattr(self.normal_form, "with_a_factor", None)
            if scaled is None:
                raise ConfigError(f"a_factor: the normal form {type(self.normal_form).__name__} "
                                  f"has no constant a to scale; use a_factor = 1")
            self.normal_form = scaled(design.a_factor)
        nf = self.normal_form
        if design.n != nf.n:
            raise ConfigError(f"beta: the plant's chain has n = {nf.n}, the design has "
                              f"n = {design.n} gains")
        self.design = design
        phi_n = float(input_gain(self.nominal_plant, nf))
        self.phi_n_at_origin = phi_n
        phi_min = design.phi_min if design.phi_min is not None else abs(phi_n)
        self.gains = FiniteTimeGains(design, chain_coefficients(self.nominal_plant, nf),
                                     float(np.sign(phi_n)), phi_min, warn=warn)
        self.row = unactuated_row(self.nominal_plant, nf) if design.a_estimator > 0 else None
        self.a_nominal = self.row[0] if self.row is not None else math.nan

    @property
    def adapts_a(self) -> bool:
        """Whether the design adapts a, the normal form's constant (``a_estimator > 0``)."""
        return self.design.a_estimator > 0

    @property
    def n_states(self) -> int:
        """Number of controller states: the M + 1 weights Theta_hat (eq. 55) and, when a is
        adapted, the estimator's 26 states."""
        return self.design.rbf.n_weights + (N_ESTIMATOR if self.adapts_a else 0)

    def _scratch_base(self) -> int:
        rbf = self.design.rbf
        return grid_scratch_size(rbf.n_inputs, len(rbf.levels) if rbf.is_grid else 0)

    def scratch_size(self) -> int:
        """Work space of the law: the factored Gaussians of grid centres (the features of
        eq. 13 themselves are never stored), and the n normal coordinates (corrected by
        a_hat when a is adapted)."""
        # + the (corrected) z, + the estimator's 24 values of work space
        return self._scratch_base() + self.design.n + (24 if self.adapts_a else 0)

    def initial_state(self) -> np.ndarray:
        """Theta_hat(0) = 0; when a is adapted, the estimator's filters at 0, R(0) = prior I
        and b(0) set so that a_hat starts at ``a_factor`` times the nominal a."""
        w = np.zeros(self.n_states)
        if self.adapts_a:
            o = self.design.rbf.n_weights
            r0 = self.design.a_estimator_prior
            w[o + 5] = 1.0  # exp(-lam t) at t = 0
            w[o + 6:o + 22] = (r0 * np.eye(N_UNKNOWN)).ravel()  # R(0) = prior I
            # b(0) = prior delta_prior: a starts at a_factor a_nom, the others at nominal
            w[o + 22] = r0 * (self.design.a_factor - 1.0)
        return w

    def state_with_a_hat(self, a: float) -> np.ndarray:
        """The initial state with the estimator's prior moved so that a_hat = a (the
        adaptation frozen at a; used to linearise the loop at the estimator's limit)."""
        if not self.adapts_a:
            raise ConfigError("a_hat: this design does not adapt a (a_estimator = 0)")
        w = self.initial_state()
        w[self.design.rbf.n_weights + 22] = self.design.a_estimator_prior * (
            float(a) / self.a_nominal - 1.0)
        return w

    def a_hat(self, w) -> float:
        """The estimate of a held in controller state w (a_estimator > 0), projected."""
        if not self.adapts_a:
            raise ConfigError("a_hat: this design does not adapt a (a_estimator = 0)")
        o = self.design.rbf.n_weights
        w = np.asarray(w, float)
        R = w[o + 6:o + 22].reshape(N_UNKNOWN, N_UNKNOWN)
        delta = np.linalg.solve(R, w[o + 22:o + 26])
        lo, hi = self.design.a_bounds
        return float(np.clip(self.a_nominal * (1.0 + delta[0]), lo * self.a_nominal,
                             hi * self.a_nominal))

    def estimator_constants(self) -> dict:
        """The estimator's constants: the nominal row (a0, g0, k0, d0), the scales of the
        gravity and centrifugal unknowns (s_g, s_k; a's is a0) and a_hat's interval."""
        a0, g0, k0, d0 = self.row
        lo, hi = self.design.a_bounds
        return {"a0": a0, "g0": g0, "k0": k0, "d0": d0, "s_g": abs(g0),
                "s_k": abs(k0) if abs(k0) > 1e-9 * abs(a0) else abs(a0),
                "a_lo": lo * a0, "a_hi": hi * a0}

    def check_reasons(self) -> dict:
        """The ``check`` hook's one code: |Theta_hat| beyond ``theta_hat_max``."""
        return {STATUS_THETA_OVERFLOW: "Theta_hat overflow"}

    def final_metrics(self, w) -> dict:
        """``final_theta_hat_norm`` (|Theta_hat| in the final state w) and, when a is
        adapted, ``final_a_hat_ratio`` (a_hat over the nominal a)."""
        m = self.design.rbf.n_weights
        out = {"final_theta_hat_norm": float(np.linalg.norm(np.asarray(w)[:m]))}
        if self.adapts_a:
            out["final_a_hat_ratio"] = self.a_hat(w) / self.a_nominal
        return out

    def packed(self) -> np.ndarray:
        """The law's parameters: a header of scalars (sign(phi_n), the gains of eq. (51), 2S
        and the other constants of eq. (55), the RBF's sizes and 1/sigma^2, the estimator's
        constants), then the chain scaling, 1/q_1..1/q_n and q_{n+1}, beta_{k-1}^{1/q_k}
        (eq. 14), 1/input_scale and the RBF's levels (with their step and ratio) or
        centres."""
        d, g, rbf = self.design, self.gains, self.design.rbf
        head = {"sign": g.phi_n_sign, "beta_n_gain": g.beta[-1] * g.g_beta,
                "g_theta": g.g_theta, "two_s": 2.0 * d.S,
                "literal": 0.0 if d.adaptive_law == "abs-2s" else 1.0, "leak": d.leak,
                "gamma": d.gamma, "theta_max": d.theta_hat_max, "n": d.n,
                "n_nodes": rbf.n_nodes, "n_levels": len(rbf.levels) if rbf.is_grid else 0,
                "inv_sigma2": 1.0 / rbf.sigma**2, "o_zc": self._scratch_base(),
                "lam_f": d.a_estimator, "a_nf": float(self.normal_form.a)
                if hasattr(self.normal_form, "a") else 0.0}
        if self.adapts_a:
            head |= self.estimator_constants()
        else:
            head |= dict.fromkeys(("a0", "g0", "k0", "d0", "s_g", "s_k", "a_lo", "a_hi"), 0.0)
        r0 = d.a_estimator_prior
        head |= {"forget": d.a_forgetting if self.adapts_a else 0.0, "r0": r0,
                 "b0": r0 * (d.a_factor - 1.0)}
        centers = () if rbf.is_grid else rbf.centers_array().ravel()
        inv_q = np.concatenate([1.0 / g.q[:d.n], g.q[d.n:]])  # the law divides by none
        return pack_values(_H, head, extra=(g.scale, inv_q, g.beta_pow,
                                            1.0 / np.asarray(rbf.input_scale, float),
                                            rbf.packed_levels(), centers))

    def to_dict(self) -> dict:
        """The design's :meth:`FiniteTimeDesign.to_dict` with ``"kind": "finite-time"``."""
        return {"kind": self.kind, **self.design.to_dict()}

    @classmethod
    def from_dict(cls, d: dict, nominal) -> FiniteTimeController:
        """The controller of a design dict (:meth:`to_dict`, a design file's table) on the
        nominal plant ``nominal``, without the Hurwitz warning."""
        return cls(FiniteTimeDesign.from_dict(d), nominal, warn=False)
