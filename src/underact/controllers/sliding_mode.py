"""Sliding-mode baseline on the scaled normal form, with a boundary layer.

Slotine & Li, *Applied Nonlinear Control*, 1991, ch. 7: on the unit-gain chain
w = scale * z of length n, the surface s = c_0 w_1 + ... + c_{n-2} w_{n-1} + w_n with
s^{n-1} + c_{n-2} s^{n-2} + ... + c_0 Hurwitz, and

    u = -sign(phi_n) (c_0 w_2 + ... + c_{n-2} w_n + k s + eta sat(s/Phi)) / (a_1...a_{n-1} phi_min).

It knows what the finite-time controller knows: the nominal model for z, sign(phi_n) and
phi_min.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..normal_forms.shape_variable import chain_coefficients, input_gain
from ..parts import Hooks, hook, layout, pack_values
from ..registry import ControllerEntry, register_controller, register_kind
from .base import ControllerBase

__all__ = ["SlidingModeController", "SlidingModeDesign", "sliding_mode_preset"]


@dataclass(frozen=True, slots=True)
class SlidingModeDesign:
    """Sliding surface poles (n - 1, negative real parts), reaching gain k, switching gain
    eta, boundary layer Phi (in the scaled coordinates w)."""

    surface_poles: tuple = (-4.6, -11.4, -51.0)  # 1/s
    k: float = 125.0  # 1/s
    eta: float = 50.0  # units of w_n'
    phi: float = 0.1  # boundary layer width in s
    name: str = "sliding-mode"

    def __post_init__(self) -> None:
        p = np.asarray(self.surface_poles, complex)
        if p.ndim != 1 or p.size < 1 or np.any(p.real >= 0):
            raise ConfigError(f"surface_poles: need poles with negative real parts, got "
                              f"{self.surface_poles}")
        for f in ("k", "eta", "phi"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"sliding-mode {f}: must be finite and > 0, got {v!r}")

    def coefficients(self) -> np.ndarray:
        """(c_0, ..., c_{n-2}) of the surface polynomial."""
        poly = np.poly(np.asarray(self.surface_poles, complex)).real
        return poly[::-1][:-1]


_H = layout("SlidingMode", ("sign", "gain", "k", "eta", "phi", "n"))
_HS = len(_H)


@hook
def _law(t, x, z, w, p, dw, scratch):
    n = int(p[_H.n])
    o = _HS
    scale = p[o:o + n]
    c = p[o + n:o + 2 * n - 1]
    s = z[n - 1] * scale[n - 1]
    v = 0.0
    for i in range(n - 1):
        s += c[i] * z[i] * scale[i]
        v += c[i] * z[i + 1] * scale[i + 1]
    sat = s / p[_H.phi]
    if sat > 1.0:
        sat = 1.0
    elif sat < -1.0:
        sat = -1.0
    v += p[_H.k] * s + p[_H.eta] * sat
    return -p[_H.sign] * p[_H.gain] * v


@hook
def _check(w, p):
    return 0


@register_kind
class SlidingModeController(ControllerBase):
    """Boundary-layer sliding mode on the scaled normal form (see module docstring)."""

    hooks = Hooks("controller", {"law": _law, "check": _check})
    kind = "sliding-mode"

    def __init__(self, nominal, design: SlidingModeDesign | None = None,
                 phi_min: float | None = None):
        design = design or SlidingModeDesign()
        super().__init__(nominal, design.name)
        nf = self.normal_form
        self.design = design
        if len(design.surface_poles) != nf.n - 1:
            raise ConfigError(f"surface_poles: the plant's chain has n = {nf.n}, so the surface "
                              f"needs {nf.n - 1} poles, got {len(design.surface_poles)}")
        a = chain_coefficients(self.nominal_plant, nf)
        self.scale = np.concatenate([[1.0], np.cumprod(a)])
        phi_n = float(input_gain(self.nominal_plant, nf))
        self.phi_n_sign = float(np.sign(phi_n))
        self.phi_min = abs(phi_n) if phi_min is None else float(phi_min)
        self.gain = 1.0 / (float(np.prod(a)) * self.phi_min)
        self.c = design.coefficients()

    def surface(self, x) -> np.ndarray:
        """s = c_0 w_1 + ... + c_{n-2} w_{n-1} + w_n at plant states x (..., n_x), shape (...);
        w = scale * z with z of the nominal normal form (eq. 7)."""
        w = self.normal_form.to_normal(x) * self.scale
        return np.einsum("...i,i->...", w[..., :-1], self.c) + w[..., -1]

    def packed(self) -> np.ndarray:
        """The law's parameters: sign(phi_n), the gain 1/(a_1...a_{n-1} phi_min), k, eta,
        Phi and n, then the chain scaling (n) and the surface coefficients (n - 1)."""
        d = self.design
        return pack_values(_H, {"sign": self.phi_n_sign, "gain": self.gain, "k": d.k,
                                "eta": d.eta, "phi": d.phi, "n": self.normal_form.n},
                           extra=(self.scale, self.c))

    def to_dict(self) -> dict:
        """The design (complex surface poles as strings) and phi_min: what :meth:`from_dict`
        reads."""
        d = self.design
        return {"kind": self.kind, "name": d.name,
                "surface_poles": [complex(p).real if complex(p).imag == 0 else str(p)
                                  for p in d.surface_poles],
                "k": d.k, "eta": d.eta, "phi": d.phi, "phi_min": self.phi_min}

    @classmethod
    def from_dict(cls, d: dict, nominal) -> SlidingModeController:
        """From :meth:`to_dict`; a missing or unknown field is a ConfigError naming it."""
        from ..errors import check_fields

        check_fields(d, what="sliding-mode controller", required=("surface_poles", "k", "eta",
                                                                   "phi"),
                     allowed=("kind", "name", "surface_poles", "k", "eta", "phi", "phi_min"))
        try:
            poles = tuple(complex(p) if isinstance(p, str) else float(p)
                          for p in d["surface_poles"])
        except (TypeError, ValueError):
            raise ConfigError(f"sliding-mode controller surface_poles: expected a list of "
                              f"numbers, got {d['surface_poles']!r}") from None
        return cls(nominal, SlidingModeDesign(surface_poles=poles, k=d["k"], eta=d["eta"],
                                              phi=d["phi"], name=d.get("name", "sliding-mode")),
                   phi_min=d.get("phi_min"))


def sliding_mode_preset(entry) -> SlidingModeDesign:
    """Sliding surface on the real parts of the tuned design's slowest n - 1 poles, the
    fastest real part as the reaching rate.

    Real parts, because n - 1 of the poles may split a conjugate pair (ROTPEN's tuned poles
    are -2.23, -7.19 and -19.29 +- 10.60j: its surface is -2.23, -7.19, -19.29, k = 19.29).
    """
    real = sorted((complex(p).real for p in entry.tuned_poles), reverse=True)
    # thin boundary layer: inside it the switching gain eta/Phi = 500 is 4x the reaching rate
    return SlidingModeDesign(surface_poles=tuple(real[:-1]), k=float(-real[-1]), eta=50.0,
                             phi=0.1)


register_controller(ControllerEntry(
    "sliding-mode", "boundary-layer sliding mode on the scaled normal form",
    lambda entry, nominal: SlidingModeController(nominal, sliding_mode_preset(entry))))
