"""The sensors of a lab rig: sampled encoders, noise, bias, and velocities from filtered
differences, as a digital controller sees its plant.

At every sample instant (every ``period`` seconds; the integration step must divide it)
each position coordinate q is read as

    r = res * floor(q / res) + bias + std * n_k        (n_k standard normal)

(an incremental encoder of resolution ``res`` rad or m per count, counted from zero; 0
for no quantization), and its velocity is estimated from the readings by the filter that
Quanser's QUBE examples use, H(s) = A s / (s + A), discretized by Tustin at the sample
period T:

    v_k = ((2 - A T) / (2 + A T)) v_{k-1} + (2 A / (2 + A T)) (r_k - r_{k-1}),   v_0 = 0

(``A`` = 0 gives the true velocity instead). ``velocity_noise_std`` adds Gaussian noise to
each velocity *estimate* (the DFKI benchmark's velocity-noise criterion), after the filter:
the filter's own recursion runs on the clean readings. The measured state, held between samples, is
what the controller's law and its normal form see; the plant, the loop elements after the
controller (a motor's back-EMF) and the divergence check keep the true state.

The noise comes from a counter-based generator (SplitMix64 of the seed, the sample index
and the channel, then Box-Muller), so a run's noise depends on its seed alone: the same
seed gives the same noise in any batch, on any number of threads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..parts import Hooks, check_real, hook, layout, pack_values, sample_steps
from ..registry import register_kind

__all__ = ["LabSensors", "tustin_velocity_coefficients", "normal_draw"]

_P = layout("LabSensors", ("steps", "seed", "res_a", "res_u", "bias_a", "bias_u", "std_a",
                           "std_u", "fa_a", "fb_a", "fa_u", "fb_u", "exact_a", "exact_u",
                           "vstd_a", "vstd_u"))
# discrete state: [y_0 .. y_3 (the measured state, the readings held between samples),
# started, the two velocity estimates before their noise]
_N_EXTRA = 3

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


@hook
def _splitmix(z):
    z = z + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@hook
def _uniform(seed, k, ch):
    """A uniform number in (0, 1) from (seed, sample index, channel)."""
    z = _splitmix(_splitmix(_splitmix(np.uint64(seed)) ^ np.uint64(k)) ^ np.uint64(ch))
    return (float(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@hook
def _normal(seed, k, ch):
    """A standard normal number from (seed, sample index, channel): Box-Muller."""
    u1 = _uniform(seed, k, 2 * ch)
    u2 = _uniform(seed, k, 2 * ch + 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@hook
def _read(q, res, bias, std, seed, k, ch):
    r = q
    if res > 0.0:
        r = res * math.floor(q / res)
    if std != 0.0:
        r += std * _normal(seed, k, ch)
    return r + bias


@hook
def _velocity(exact, v_true, started, fa, fb, v_prev, r, r_prev):
    """One axis's velocity: the true one, or the Tustin filter of the readings (0 at the
    first sample)."""
    if exact != 0.0:
        return v_true
    if started:
        return fa * v_prev + fb * (r - r_prev)
    return 0.0


@hook
def _update(d, p, ra, ru, va, vu):
    """One sample of the readings ra, ru (q_a, q_u): the velocity filters' step, and d the
    measured state [ra, v_a, ru, v_u], started, the clean estimates (va, vu: the true
    velocities, taken by an axis whose filter is off). An exported controller runs this on
    its encoder readings."""
    started = d[4] != 0.0
    # d[0], d[2] still hold the previous readings, d[5], d[6] the previous clean estimates
    d[5] = _velocity(p[_P.exact_a], va, started, p[_P.fa_a], p[_P.fb_a], d[5], ra, d[0])
    d[6] = _velocity(p[_P.exact_u], vu, started, p[_P.fa_u], p[_P.fb_u], d[6], ru, d[2])
    d[1] = d[5]
    d[3] = d[6]
    d[0] = ra
    d[2] = ru
    d[4] = 1.0


@hook
def _measure(k, t, x, d, p):
    m = int(p[_P.steps])
    if k % m != 0:
        return
    j = k // m  # the sample index
    seed = int(p[_P.seed])
    ra = _read(x[0], p[_P.res_a], p[_P.bias_a], p[_P.std_a], seed, j, 0)
    ru = _read(x[2], p[_P.res_u], p[_P.bias_u], p[_P.std_u], seed, j, 1)
    _update(d, p, ra, ru, x[1], x[3])
    if p[_P.vstd_a] != 0.0:  # the estimates' own noise: channels 2 and 3
        d[1] += p[_P.vstd_a] * _normal(seed, j, 2)
    if p[_P.vstd_u] != 0.0:
        d[3] += p[_P.vstd_u] * _normal(seed, j, 3)


def tustin_velocity_coefficients(bandwidth: float, period: float) -> tuple[float, float]:
    """(a, b) of v_k = a v_{k-1} + b (r_k - r_{k-1}): A s/(s + A) by Tustin at period T."""
    A, T = float(bandwidth), float(period)
    return (2.0 - A * T) / (2.0 + A * T), 2.0 * A / (2.0 + A * T)


def normal_draw(seed: int, k: int, channel: int) -> float:
    """The standard normal number the sensor draws at sample ``k`` on ``channel``."""
    return float(_normal(int(seed), int(k), int(channel)))


@register_kind
@dataclass(frozen=True)
class LabSensors:
    """Sampled encoders with noise and filtered velocities, for the two position coordinates
    (q_a, q_u) of a built-in plant (state [q_a, q_a', q_u, q_u']).

    ``resolution``: units per count (0: not quantized); ``velocity_bandwidth``: A (1/s) of
    each velocity filter, 0 for the true velocity; ``noise_std`` and ``bias`` in the
    positions' units; ``seed``: the noise's seed (an integer >= 0).
    """

    period: float
    resolution: tuple = (0.0, 0.0)
    velocity_bandwidth: tuple = (50.0, 100.0)
    noise_std: tuple = (0.0, 0.0)
    bias: tuple = (0.0, 0.0)
    seed: int = 0
    velocity_noise_std: tuple = (0.0, 0.0)  # on the velocity estimates (rad/s or m/s)
    hooks = Hooks("sensor", {"measure": _measure})
    kind = "lab-sensors"

    def __post_init__(self) -> None:
        check_real("sensor ", "period", self.period, lo=0.0, lo_open=True)
        for name in ("resolution", "velocity_bandwidth", "noise_std", "bias",
                     "velocity_noise_std"):
            v = getattr(self, name)
            if not (isinstance(v, (tuple, list)) and len(v) == 2):
                raise ConfigError(f"sensor {name}: give two values (q_a, q_u), got {v!r}")
            lo = -math.inf if name == "bias" else 0.0
            vals = tuple(check_real(f"sensor {name}", f"[{i}]", x, lo=lo)
                         for i, x in enumerate(v))
            object.__setattr__(self, name, vals)
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**53):
            raise ConfigError(f"sensor seed: must be an integer in [0, 2^53), got {self.seed!r}")

    def steps_per_sample(self, dt: float) -> int:
        """The period in integration steps; a ConfigError unless a whole number (>= 1)."""
        return sample_steps(self.period, dt, "sensor period")

    def packed(self, *, dt: float, n_states: int) -> np.ndarray:
        """The layout of the ``measure`` hook at the integration step ``dt``."""
        if n_states != 4:
            raise ConfigError(f"sensor: LabSensors reads a state [q_a, q_a', q_u, q_u'], the "
                              f"plant has {n_states} states")
        T = self.steps_per_sample(dt) * dt
        (fa_a, fb_a), (fa_u, fb_u) = (tustin_velocity_coefficients(A, T)
                                      for A in self.velocity_bandwidth)
        return pack_values(_P, {
            "steps": float(self.steps_per_sample(dt)), "seed": float(self.seed),
            "res_a": self.resolution[0], "res_u": self.resolution[1],
            "bias_a": self.bias[0], "bias_u": self.bias[1],
            "std_a": self.noise_std[0], "std_u": self.noise_std[1],
            "fa_a": fa_a, "fb_a": fb_a, "fa_u": fa_u, "fb_u": fb_u,
            "exact_a": 1.0 if self.velocity_bandwidth[0] == 0 else 0.0,
            "exact_u": 1.0 if self.velocity_bandwidth[1] == 0 else 0.0,
            "vstd_a": self.velocity_noise_std[0], "vstd_u": self.velocity_noise_std[1]})

    def initial_discrete(self, *, n_states: int) -> np.ndarray:
        """The measured state (replaced by the first sample, at t = 0) and whether that
        sample has been taken."""
        return np.zeros(n_states + _N_EXTRA)

    def to_dict(self) -> dict:
        """``kind`` and every field: what :meth:`from_dict` reads."""
        return {"kind": self.kind, "period": self.period, "resolution": list(self.resolution),
                "velocity_bandwidth": list(self.velocity_bandwidth),
                "noise_std": list(self.noise_std), "bias": list(self.bias), "seed": self.seed,
                "velocity_noise_std": list(self.velocity_noise_std)}

    @classmethod
    def from_dict(cls, d: dict, nominal=None) -> LabSensors:
        """The sensors of :meth:`to_dict` (``nominal`` is not used)."""
        return cls(period=d["period"], resolution=tuple(d["resolution"]),
                   velocity_bandwidth=tuple(d["velocity_bandwidth"]),
                   noise_std=tuple(d["noise_std"]), bias=tuple(d["bias"]), seed=int(d["seed"]),
                   velocity_noise_std=tuple(d.get("velocity_noise_std", (0.0, 0.0))))
