"""Named controller designs: ``paper`` (as printed) and ``tuned`` (the repair, SPEC.md section 8)."""

from __future__ import annotations

from ..errors import ConfigError
from ..networks.rbf import RBFNetwork
from .design import gains_from_poles
from .finite_time import FiniteTimeDesign

__all__ = ["PAPER_BETA", "PAPER_GAMMA", "TUNED_POLES", "TUNED_GAMMA", "preset_design",
           "CONTROLLER_PRESETS"]

# Section 4 of the paper: kappa = 10, beta = (13, 12, 11, 20), Gamma = 500 I.
PAPER_BETA = (13.0, 12.0, 11.0, 20.0)
PAPER_GAMMA = 500.0

# Poles (1/s) of the linear analog for the repaired design, per plant: those of the
# reference gain sets of SPEC.md section 8, beta = (3, 12, 48, 192) for the QUBE and
# (1.5, 6, 18, 48) for ROTPEN. Distinct poles spread by a factor 2.5-4.5 behaved
# better than a repeated pole there.
TUNED_POLES = {
    "qube-servo-2": (-125.34583934290603, -50.69732926226456, -11.361545240781233,
                     -4.595286154048145),
    "rotpen": (-19.28867029 + 10.60164067j, -19.28867029 - 10.60164067j, -7.190312475864592,
               -2.232346938055109),
}
# Adaptive gain Gamma (scalar times identity): 1e-4, in SPEC.md's range 1e-4..1e-2.
TUNED_GAMMA = {"qube-servo-2": 1e-4, "rotpen": 1e-4}

CONTROLLER_PRESETS = ("tuned", "paper")


def preset_design(name: str = "tuned", plant: str = "qube-servo-2") -> FiniteTimeDesign:
    """The ``tuned`` (default) or ``paper`` design for a named plant."""
    if name == "paper":
        return FiniteTimeDesign(name="paper", beta=PAPER_BETA, gamma=PAPER_GAMMA,
                                rbf=RBFNetwork.grid(4), chain_scaling=False)
    if name == "tuned":
        if plant not in TUNED_POLES:
            raise ConfigError(f"plant: no tuned design for {plant!r}; choose one of "
                              f"{', '.join(TUNED_POLES)}")
        beta = tuple(gains_from_poles(TUNED_POLES[plant]))
        return FiniteTimeDesign(name="tuned", beta=beta, gamma=TUNED_GAMMA[plant],
                                rbf=RBFNetwork.grid(4), chain_scaling=True)
    raise ConfigError(f"controller: unknown preset {name!r}; choose one of "
                      f"{', '.join(CONTROLLER_PRESETS)}")
