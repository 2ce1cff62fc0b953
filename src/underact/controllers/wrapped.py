"""A controller with loop elements at its output: ``Saturated(ctrl, u_max)`` and friends.

The elements act in order, the innermost first, between the controller's output and the
plant's input; ``Saturated(Saturated(c, 0.01), 1.0)`` clips at 0.01 and then at 1.0. The
inner controller's own state evolves by its own law, unaware of the elements.
"""

from __future__ import annotations

from ..elements.saturation import Saturation

__all__ = ["Wrapped", "Saturated", "unwrap"]


class Wrapped:
    """``inner`` followed by ``elements`` (see the module docstring)."""

    def __init__(self, inner, *elements):
        if not elements:
            raise ValueError("Wrapped: give at least one element")
        self.inner = inner
        self.elements = tuple(elements)

    @property
    def name(self) -> str:
        """The innermost controller's name."""
        return unwrap(self)[0].name

    def to_dict(self) -> dict:
        """The innermost controller's ``to_dict()`` with ``"elements"``: each element's, in
        signal order."""
        base, elements = unwrap(self)
        return {**base.to_dict(), "elements": [e.to_dict() for e in elements]}

    def __repr__(self) -> str:
        return f"Wrapped({self.inner!r}, {', '.join(map(repr, self.elements))})"


def Saturated(inner, u_max: float) -> Wrapped:
    """``inner`` with its output clipped at |u| <= u_max."""
    return Wrapped(inner, Saturation(u_max))


def unwrap(ctrl) -> tuple[object, tuple]:
    """(the innermost controller, its elements in signal order)."""
    elements: tuple = ()
    while isinstance(ctrl, Wrapped):
        elements = ctrl.elements + elements
        ctrl = ctrl.inner
    return ctrl, elements
