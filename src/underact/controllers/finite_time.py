"""Adaptive RBFNN finite-time controller, eq. (14), (28), (51), (55) (SPEC.md sections 4-5, 8).

On a normal-form chain of length n the controller runs on the scaled
coordinates ``w_1 = z_1``, ``w_{i+1} = a_1 ... a_i z_{i+1}`` (chain scaling to
unit gain, SPEC.md section 8; the paper has no scaling, a_i = 1):

    e_1 = w_1,   e_k = spow(w_k, 1/q_k) + beta_{k-1}^{1/q_k} e_{k-1}          (eq. 14, 28)
    u   = -sign(phi_n) (beta_n g_beta + Theta^T varpi_bar(z) g_theta) spow(e_n, q_{n+1})   (51)
    Theta'  = Gamma (varpi_bar(z) |e_n|^{2S} - leak Theta)                    (55)

with ``g_beta = g_theta = 1/(a_1...a_{n-1} phi_min)`` in the repaired design and
``g_beta = 1, g_theta = 1/phi_min`` in the printed one (where beta_n = n rho/phi_min
already contains phi_min). The printed (55) reads ``e_n^{q_{n+1}}``; the proof needs
Theta' >= 0 and every term of V' has degree 2S, so the default is |e_n|^{2S}
(SPEC.md section 5); ``adaptive_law="literal"`` gives the literal reading.
``leak > 0`` is sigma-modification (Ioannou & Kokotovic), a remedy for drift,
off by default (a deviation from the paper).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ConfigError
from ..networks.rbf import RBFNetwork
from ..normal_forms.rotary_pendulum import chain_coefficients, input_gain, to_normal
from ..plants.rotary_pendulum import RotaryPendulumParams
from ..powers import apow, homogeneous_exponents, spow
from .design import check_hurwitz

__all__ = ["FiniteTimeDesign", "FiniteTimeLaw", "FiniteTimeController", "ADAPTIVE_LAWS"]

ADAPTIVE_LAWS = ("abs-2s", "literal")


@dataclass(frozen=True, slots=True)
class FiniteTimeDesign:
    """Everything that defines a finite-time controller, independent of the plant's truth."""

    name: str
    beta: tuple  # beta_1..beta_n (> 0)
    gamma: float  # adaptive gain Gamma (scalar times identity), >= 0
    rbf: RBFNetwork = field(default_factory=RBFNetwork.grid)
    tau: float | None = None  # degree of homogeneity; None = the paper's -2/(4n+1)
    chain_scaling: bool = True  # scale the chain to unit gain (SPEC.md section 8)
    adaptive_law: str = "abs-2s"  # "abs-2s" (default) or "literal" reading of (55)
    leak: float = 0.0  # sigma-modification rate (1/s); 0 = the paper's law
    phi_min: float | None = None  # lower bound on |phi_n|; None = nominal |phi_n(0)|
    theta_hat_max: float = 1e12  # |Theta_hat| beyond this counts as overflow (divergence)

    def __post_init__(self) -> None:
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
            raise ConfigError(f"rbf: network has {self.rbf.n_inputs} inputs, chain has n = {n}")
        if not (self.theta_hat_max > 0):
            raise ConfigError(f"theta_hat_max: must be > 0, got {self.theta_hat_max!r}")

    @property
    def n(self) -> int:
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
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return {
            "name": self.name, "beta": list(self.beta), "gamma": self.gamma,
            "tau": self.tau, "chain_scaling": self.chain_scaling,
            "adaptive_law": self.adaptive_law, "leak": self.leak, "phi_min": self.phi_min,
            "theta_hat_max": self.theta_hat_max, "rbf": self.rbf.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> FiniteTimeDesign:
        d = dict(d)
        rbf = d.pop("rbf", None)
        d.pop("kind", None)
        if rbf is not None:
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
        return cls(**d)


class FiniteTimeLaw:
    """The finite-time law on a generic chain of length n (float64 numpy reference).

    Parameters
    ----------
    design : FiniteTimeDesign
    chain_coeffs : array (n-1,)
        a_1..a_{n-1} of the linearised chain z_i' ~ a_i z_{i+1}; ignored (taken as 1)
        when ``design.chain_scaling`` is False.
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
        self.centers = design.rbf.centers_array()
        self.hurwitz = check_hurwitz(self.beta, warn=warn, label=f"design {design.name!r}")

    @property
    def n(self) -> int:
        return self.design.n

    @property
    def n_weights(self) -> int:
        return self.design.rbf.n_weights

    def errors(self, z) -> np.ndarray:
        """e_1..e_n of eq. (14) at normal coordinates z, shape (..., n)."""
        z = np.asarray(z, dtype=np.float64)
        w = z * self.scale
        e = np.empty_like(w)
        e[..., 0] = w[..., 0]
        for k in range(1, self.n):
            e[..., k] = spow(w[..., k], 1.0 / self.q[k]) + self.beta_pow[k] * e[..., k - 1]
        return e

    def features(self, z) -> np.ndarray:
        return self.design.rbf.features(z)

    def control(self, z, theta_hat) -> np.ndarray:
        """u of eq. (51)."""
        e_n = self.errors(z)[..., -1]
        th = np.einsum("...i,...i->...", np.asarray(theta_hat, float), self.features(z))
        gain = self.beta[-1] * self.g_beta + th * self.g_theta
        return -self.phi_n_sign * gain * spow(e_n, self.q[self.n])

    def theta_hat_rate(self, z, theta_hat) -> np.ndarray:
        """Theta_hat' of eq. (55) (or its literal reading), with optional leakage."""
        d = self.design
        e_n = self.errors(z)[..., -1]
        if d.adaptive_law == "abs-2s":
            drive = apow(e_n, 2.0 * d.S)
        else:
            drive = spow(e_n, self.q[self.n])
        rate = self.features(z) * drive[..., None]
        if d.leak:
            rate = rate - d.leak * np.asarray(theta_hat, float)
        return d.gamma * rate


class FiniteTimeController:
    """Controller object for the rotary pendulum: z from the nominal model, then the law.

    Follows the project's controller interface: ``initial_state()``,
    ``control(t, x, theta_hat)``, ``state_derivative(t, x, theta_hat)``.
    """

    kind = "finite-time"

    def __init__(self, design: FiniteTimeDesign, nominal: RotaryPendulumParams, *,
                 warn: bool = True):
        if design.n != 4:
            raise ConfigError(f"beta: the rotary pendulum's chain has n = 4, design has "
                              f"n = {design.n}")
        self.design = design
        self.nominal = nominal
        b4 = float(input_gain(nominal, 0.0))
        self.phi_n_at_origin = b4
        phi_min = design.phi_min if design.phi_min is not None else abs(b4)
        self.law = FiniteTimeLaw(design, chain_coefficients(nominal), float(np.sign(b4)),
                                 phi_min, warn=warn)

    @property
    def name(self) -> str:
        return self.design.name

    @property
    def n_states(self) -> int:
        return self.law.n_weights

    def to_dict(self) -> dict:
        return {"kind": self.kind, **self.design.to_dict()}

    def initial_state(self) -> np.ndarray:
        """Theta_hat(0) = 0 (eq. 55)."""
        return np.zeros(self.law.n_weights)

    def control(self, t, x, theta_hat) -> np.ndarray:
        del t
        return self.law.control(to_normal(x, self.nominal), theta_hat)

    def state_derivative(self, t, x, theta_hat) -> np.ndarray:
        del t
        return self.law.theta_hat_rate(to_normal(x, self.nominal), theta_hat)
