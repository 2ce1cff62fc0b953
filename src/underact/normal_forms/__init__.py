"""Global changes of coordinates to the cascaded normal form (eq. 7-9)."""

from .rotary_pendulum import chain_coefficients, from_normal, input_gain, to_normal

__all__ = ["to_normal", "from_normal", "chain_coefficients", "input_gain"]
