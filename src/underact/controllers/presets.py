"""Named finite-time designs: ``paper`` (as printed), ``tuned`` (the repair, the default) and
``backstepping`` (the tuned gains with tau = 0, asymptotic, a fixed), and ``tuned-nominal`` (the
earlier default, tuned on the nominal plant alone, kept for comparison).

The repair (docs/controller.md): the chain is scaled to unit gain, the gains come from pole
placement of the linear analog, and Gamma is of order 1e-4. Each plant's registry entry
gives its poles, Gamma and the normal form's a_factor, found by ``underact tune --robust``
over the uncertainty set the entry's ``designed_for`` names (docs/robustness.md).
"""

from __future__ import annotations

from ..networks.rbf import RBFNetwork
from ..registry import ControllerEntry, PlantEntry, register_controller
from .design import gains_from_poles
from .finite_time import FiniteTimeController, FiniteTimeDesign

__all__ = ["PAPER_BETA", "PAPER_GAMMA", "HARDWARE_TAU", "preset_design", "CONTROLLER_PRESETS",
           "default_controller"]

# Section 4 of the paper: kappa = 10, beta = (13, 12, 11, 20), Gamma = 500 I.
PAPER_BETA = (13.0, 12.0, 11.0, 20.0)
PAPER_GAMMA = 500.0

CONTROLLER_PRESETS = ("tuned", "paper", "backstepping", "tuned-nominal", "hardware")

# The `hardware` design's degree of homogeneity: milder than the paper's -2/(4n+1) = -0.118
# for n = 4 (exponents q = 1, 0.95, 0.9, 0.85, 0.8 instead of 1 ... 0.53), still finite-time.
# The paper's fractional powers turn one encoder count into a limit cycle of about one count.
# Chosen on the rig's draws of seed 0 (montecarlo --loop rig, +-20 % plus the rig spread):
# QUBE near-upright median residual 0.0039 -> 0.00053 rad (100 draws), tilted 191 -> 194 of
# 200; cart-pole 189 -> 200 of 200; ROTPEN 200 of 200 both; QUBE swing-up 100 of 100
# (tau -0.02 ... -0.08 measured alike; docs/hardware.md)
HARDWARE_TAU = -0.05


def preset_design(name: str, entry: PlantEntry) -> FiniteTimeDesign:
    """The ``tuned`` (default), ``paper`` or ``backstepping`` design for a plant entry."""
    from ..errors import ConfigError, NotAvailableError

    rbf = RBFNetwork.grid(4, input_scale=entry.rbf_input_scale)
    if name == "paper":
        return FiniteTimeDesign(name="paper", beta=PAPER_BETA, gamma=PAPER_GAMMA, rbf=rbf,
                                chain_scaling=False)
    if name in ("tuned", "backstepping"):
        beta = tuple(gains_from_poles(entry.tuned_poles))
        d = FiniteTimeDesign(name="tuned", beta=beta, gamma=entry.tuned_gamma, rbf=rbf,
                             chain_scaling=True, a_factor=entry.tuned_a_factor,
                             a_estimator=entry.tuned_a_estimator)
        # backstepping: the same gains and a_factor with tau = 0, without the estimator of
        # a: with it the linear law diverges from the 60 degree start within 45 ms (a_hat's
        # early move shifts z_1 by up to 0.4 rad, which a linear law passes on uncompressed)
        return d if name == "tuned" else d.with_(tau=0.0, name="backstepping", a_estimator=0.0)
    if name == "hardware":
        if entry.hardware_poles is None:
            raise NotAvailableError(f"controller: plant {entry.name!r} has no 'hardware' design")
        return FiniteTimeDesign(name="hardware", beta=tuple(gains_from_poles(entry.hardware_poles)),
                                gamma=entry.tuned_gamma, rbf=rbf, chain_scaling=True,
                                a_factor=entry.tuned_a_factor, a_estimator=50.0,
                                tau=HARDWARE_TAU)
    if name == "tuned-nominal":
        if entry.nominal_tuned_poles is None:
            raise NotAvailableError(f"controller: plant {entry.name!r} has no 'tuned-nominal' design "
                              f"(its default was tuned for uncertainty from the start)")
        beta = tuple(gains_from_poles(entry.nominal_tuned_poles))
        return FiniteTimeDesign(name="tuned-nominal", beta=beta,
                                gamma=float(entry.nominal_tuned_gamma), rbf=rbf,
                                chain_scaling=True, a_factor=1.0)
    raise ConfigError(f"controller: unknown preset {name!r}; choose one of "
                      f"{', '.join(CONTROLLER_PRESETS)}")


def _builder(name: str):
    return lambda entry, nominal: FiniteTimeController(preset_design(name, entry), nominal,
                                                       warn=False)


register_controller(ControllerEntry("tuned", "the repaired finite-time design, adapting a "
                                    "(default)",
                                    _builder("tuned")))
register_controller(ControllerEntry("paper", "the finite-time design exactly as printed",
                                    _builder("paper")))
register_controller(ControllerEntry("tuned-nominal", "the earlier default, tuned on the "
                                    "nominal plant (a_factor 1)", _builder("tuned-nominal")))
register_controller(ControllerEntry("hardware", "the finite-time design with slower gains "
                                    "chosen under the realistic loop (hardware-check)",
                                    _builder("hardware"), compare=False))
register_controller(ControllerEntry("backstepping", "the tuned gains with tau = 0 "
                                    "(asymptotic), a fixed",
                                    _builder("backstepping")))


def default_controller(entry: PlantEntry, loop: str = "ideal") -> str:
    """The plant's default design for a loop: ``tuned`` in the ideal loop; on the rig the
    finite-time design chosen under the rig's loop (``hardware``) where the plant has one,
    else ``tuned`` (``underact list`` shows which serves which loop)."""
    if loop == "rig" and entry.hardware_poles is not None:
        return "hardware"
    return "tuned"
