"""underact: finite-time adaptive RBFNN control of underactuated mechanical systems.

Implements Ghommam & Chemori, "Adaptive RBFNN finite-time control of normal forms
for underactuated mechanical systems", Nonlinear Dynamics 90(1), 2017, with the
repairs of SPEC.md section 8.
"""

from ._version import __version__
from .controllers import FiniteTimeController, FiniteTimeDesign, gains_from_poles, preset_design
from .errors import ConfigError, NormalFormError
from .networks import RBFNetwork
from .normal_forms import from_normal, to_normal
from .plants import RotaryPendulum, RotaryPendulumParams, plant_params
from .simulation import BatchResult, Disturbance, SimulationResult, simulate, simulate_batch

__all__ = [
    "__version__", "RotaryPendulum", "RotaryPendulumParams", "plant_params", "to_normal",
    "from_normal", "RBFNetwork", "FiniteTimeDesign", "FiniteTimeController", "preset_design",
    "simulate", "Disturbance", "SimulationResult", "ConfigError", "NormalFormError",
    "gains_from_poles", "simulate_batch", "BatchResult",
]
