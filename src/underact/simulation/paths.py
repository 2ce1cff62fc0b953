"""What two engine paths guarantee each other: the tolerances of docs/numerics.md ("Across
machines and engine paths").

The same path (the scalar one, or one lane width) repeats a run bit for bit. Two paths
differ in round-off only (libmvec's vector math against libm, the order of a few
operations), which RK4's short unstable windows on these loops amplify; so across paths the
outcomes are the same and the metrics agree within the tolerances below, not to the bit.
The lane tests hold every path to them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["CROSS_PATH", "compare_across_paths"]

CROSS_PATH = {
    # settling, divergence and stop times: within this many RK4 steps
    "time_steps": 10,
    # peak |u|, control energy, ISE, the saturated fraction, final |Theta_hat| and the like
    "rtol": 1e-4,
    # residuals (the finite-time law's chattering floor, about 1e-6 in state units, changes
    # with round-off by tens of percent): within this absolute amount, in state units
    "residual_atol": 1e-4,
}
OUTCOMES = ("settled", "diverged", "divergence_reason")


def _missing(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def compare_across_paths(a: Mapping, b: Mapping, dt: float) -> dict[str, tuple[bool, str]]:
    """Each metric of ``a`` that ``b`` has, as ``(within the cross-path tolerance, the
    tolerance in words)``: outcomes equal, times within ``time_steps * dt``, residuals within
    ``residual_atol``, every other number within ``rtol``; a metric measured on one side only
    fails."""
    out = {}
    t_tol = CROSS_PATH["time_steps"] * dt
    for k, x in a.items():
        if k not in b or k == "run_id":
            continue
        y = b[k]
        if k in OUTCOMES or isinstance(x, (bool, str)) or _missing(x) or _missing(y):
            out[k] = (x == y or (_missing(x) and _missing(y)), "equal")
        elif k.endswith("_s") or k == "t_reached":
            out[k] = (abs(x - y) <= t_tol * (1 + 1e-9), f"within {t_tol:g} s")
        elif k.startswith("residual_"):
            out[k] = (abs(x - y) <= CROSS_PATH["residual_atol"],
                      f"within {CROSS_PATH['residual_atol']:g}")
        else:
            rtol = CROSS_PATH["rtol"]
            out[k] = (abs(x - y) <= rtol * max(abs(x), abs(y)) or x == y,
                      f"within {rtol:g} relative")
    return out
