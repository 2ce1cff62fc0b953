"""Controllers: the finite-time adaptive RBFNN law (eq. 14, 51, 55) and its design tools."""

from .design import check_hurwitz, gains_from_poles, linear_analog_poles
from .finite_time import FiniteTimeController, FiniteTimeDesign, FiniteTimeLaw
from .presets import preset_design

__all__ = ["FiniteTimeDesign", "FiniteTimeLaw", "FiniteTimeController", "preset_design",
           "gains_from_poles", "linear_analog_poles", "check_hurwitz"]
