r"""
A controller, an element and an observer of your own
====================================================

A controller, a loop element and an observer defined outside the package, run through
the compiled kernel in a batch.

A linear state feedback on the scaled normal form (a "PD on the chain"): with
w = scale * z (the chain scaled to unit gain, as the repaired design does), ::

    u = -sign(phi_n) (k_1 w_1 + ... + k_n w_n) / (a_1 ... a_{n-1} phi_min),

where s^n + k_n s^{n-1} + ... + k_1 has the chosen poles. The law is written once, as a
compiled hook; ``simulate`` builds a kernel for it like for any built-in controller. The
same holds for the ``Deadband`` element (the actuator ignores \|u\| below a threshold, as a
motor with static friction does) and the ``PeakArmAngle`` observer (max \|theta\| of a run,
a new column of the result table). ::

    python examples/custom_controller.py
"""

from __future__ import annotations

import numpy as np

import underact as ua
from underact.controllers.base import ControllerBase
from underact.normal_forms import chain_coefficients, input_gain
from underact.parts import Hooks, hook, layout

# the law's packed parameters, by name: the gain, then the chain's n gains k_i scale_i, from
# index k0 on (the rule of docs/architecture.md: compiled code reads p through the index
# constants of a layout, never through bare numbers)
_P = layout("ChainPD", ("gain", "k0"))


@hook
def chain_pd_law(t, x, z, w, p, dw, scratch):
    v = 0.0
    for i in range(z.shape[0]):
        v += p[_P.k0 + i] * z[i]
    return -p[_P.gain] * v


@hook
def never_diverges(w, p):
    return 0


@hook
def deadband_sample(k, t, u, x, c, d, p):
    pass


@hook
def deadband_apply(t, u, x, c, d, p, dc):
    if abs(u) < p[0]:
        return 0.0, 1.0  # flag: the element is limiting
    return u, 0.0


class Deadband:
    """The plant's input is 0 while |u| < width (units of the input)."""

    hooks = Hooks("element", {"sample": deadband_sample, "apply": deadband_apply})
    kind = "deadband"
    n_continuous = 0
    n_discrete = 0

    def __init__(self, width: float):
        self.width = float(width)

    def packed(self, *, dt: float) -> np.ndarray:
        return np.array([self.width])

    def initial_discrete(self) -> np.ndarray:
        return np.zeros(0)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "width": self.width}


@hook
def peak_start(acc, p, t, X, u, u_cmd, flag):
    acc[0] = abs(X[0])


@hook
def peak_update(acc, p, t, dt, X, u, u_cmd, flag):
    v = abs(X[0])
    if v > acc[0]:
        acc[0] = v
    return False


class PeakArmAngle:
    """max |x[0]| over the run (the arm angle of the rotary pendulum)."""

    hooks = Hooks("observer", {"start": peak_start, "update": peak_update})
    kind = "peak-arm-angle"

    def n_acc(self, ctx) -> int:
        return 1

    def packed(self, ctx) -> np.ndarray:
        return np.zeros(0)

    def initial(self, ctx) -> np.ndarray:
        return np.zeros(1)

    def columns(self, acc, run) -> dict:
        return {"peak_abs_theta": float(acc[0])}

    def to_dict(self) -> dict:
        return {"kind": self.kind}


class ChainPD(ControllerBase):
    """Pole placement on the scaled normal-form chain (no controller state)."""

    hooks = Hooks("controller", {"law": chain_pd_law, "check": never_diverges})
    kind = "chain-pd"

    def __init__(self, nominal, poles):
        super().__init__(nominal, "chain-pd")
        nf = self.normal_form
        a = chain_coefficients(self.nominal_plant, nf)
        phi_n = float(input_gain(self.nominal_plant, nf))
        self.scale = np.concatenate([[1.0], np.cumprod(a)])
        self.gain = float(np.sign(phi_n)) / (float(np.prod(a)) * abs(phi_n))
        coeffs = np.poly(poles).real  # [1, k_n, ..., k_1]
        self.k = coeffs[::-1][:-1]  # k_1..k_n

    def packed(self) -> np.ndarray:
        # the layout _P: the gain, then k_i scale_i for i = 1..n
        return np.concatenate([[self.gain], self.k * self.scale])

    def to_dict(self) -> dict:
        return {"kind": self.kind, "name": self.name, "k": self.k.tolist()}


def main() -> None:
    entry = ua.plant_entry("qube-servo-2")
    nominal = entry.params()
    pd = ChainPD(nominal, poles=(-4.6, -11.4, -51.0, -125.0))
    plants = ua.random_plants(nominal, 40, spread=0.2, seed=5)
    x0 = entry.scenario("near-upright").x0
    table = ua.simulate(plants, pd, x0, t_final=8.0, stop_on_settle=True, seeds=5)
    tuned = ua.simulate(plants, ua.FiniteTimeController(ua.preset_design("tuned", entry),
                                                        nominal), x0, t_final=8.0,
                        stop_on_settle=True, seeds=5)
    for name, t in (("chain-pd (this file)", table), ("tuned (built in)", tuned)):
        settled = t["settled"]
        ts = t["settling_time_s"][settled]
        print(f"{name:22s} settled {int(settled.sum())}/{len(t)}, "
              f"median settling time {np.median(ts):.3f} s, "
              f"median peak |u| {np.median(t['peak_abs_u']):.4f} N·m, "
              f"diverged {int(t['diverged'].sum())}")
    print(table.to_pandas()[["run_id", "settled", "settling_time_s", "peak_abs_u",
                             "control_energy"]].head().to_string(index=False))
    # the element and the observer: a 2 mN·m dead band, and the arm's peak excursion
    obs = ua.observers.default_observers() + (PeakArmAngle(),)
    banded = ua.simulate(plants[:8], pd, x0, t_final=8.0, elements=(Deadband(0.002),),
                         observers=obs)
    free = ua.simulate(plants[:8], pd, x0, t_final=8.0, observers=obs)
    for name, t in (("without dead band", free), ("with a 2 mN·m dead band", banded)):
        print(f"chain-pd {name:26s} settled {int(t['settled'].sum())}/8, median peak |theta| "
              f"{np.median(t['peak_abs_theta']):.4f} rad, median fraction in the band "
              f"{np.median(t['saturated_fraction']):.3f}")


if __name__ == "__main__":
    main()
