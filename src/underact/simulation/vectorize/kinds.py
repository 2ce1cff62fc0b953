"""The kinds of the vectorizer's values (the lattice of its kind inference) and the error
for a construct it does not rewrite."""

from __future__ import annotations

from enum import StrEnum

__all__ = ["Unsupported", "Kind", "UNIFORM", "VARYING", "join", "varying", "is_varying"]


class Unsupported(Exception):
    """A construct the vectorizer does not rewrite (the call then runs lane by lane)."""


class Kind(StrEnum):
    """What a value is in the lane version of a hook: the kind inference's lattice.

    ======  ====================================================================
    kind    value
    ======  ====================================================================
    UI      a uniform int (the same in every run of the block: loop counters, offsets)
    U       a uniform number (``t``, literals, a uniform parameter)
    B       a uniform bool
    I       a varying int (one per run, held in a float vector)
    V       a varying float (a ``LaneVec``)
    M       a varying mask (a ``LaneMask``)
    A       a lane array, ``(entries, W)``
    R       a per-run row (a run's row of a table by run, e.g. its saved samples); in the
            lane version the block's rows of the table, lane l its row l
    UA      a uniform int array (the layout ``LAY``)
    SHAPE   an array's shape
    NONE    no value
    TUPLE   the tag of a tuple kind, ``(Kind.TUPLE, kind, ...)``
    ======  ====================================================================

    A ``StrEnum``: each kind equals its one- or two-letter string, the form the kernel
    factory and the generated names have always used.
    """

    UI = "ui"
    U = "u"
    B = "b"
    I = "i"
    V = "v"
    M = "m"
    A = "a"
    R = "r"
    UA = "ua"
    SHAPE = "shape"
    NONE = "none"
    TUPLE = "t"


UNIFORM = {Kind.UI, Kind.U, Kind.B}


VARYING = {Kind.I, Kind.V, Kind.M}


def join(a, b):  # noqa: PLR0911 (one return per pair of kinds)
    """The kind of a variable assigned values of kinds a and b."""
    if a is None:
        return b
    if b is None or a == b:
        return a
    if isinstance(a, tuple) or isinstance(b, tuple):
        if isinstance(a, tuple) and isinstance(b, tuple) and len(a) == len(b):
            return (Kind.TUPLE,) + tuple(join(x, y) for x, y in zip(a[1:], b[1:], strict=True))
        raise Unsupported(f"a variable holds both {a} and {b}")
    pair = {a, b}
    if pair <= {Kind.UI, Kind.U}:
        return Kind.U
    if pair <= {Kind.UI, Kind.I}:
        return Kind.I
    if pair <= {Kind.UI, Kind.U, Kind.I, Kind.V}:
        return Kind.V
    if pair <= {Kind.B, Kind.M}:
        return Kind.M
    raise Unsupported(f"a variable holds both {a} and {b}")


def varying(k):
    """The kind of a value of kind k once it differs between lanes."""
    return {Kind.UI: Kind.I, Kind.U: Kind.V, Kind.B: Kind.M}.get(k, k) if not isinstance(k, tuple) else \
        (Kind.TUPLE,) + tuple(varying(x) for x in k[1:])


def is_varying(k) -> bool:
    """Whether a value of kind k differs between lanes (a tuple: any of its members)."""
    if isinstance(k, tuple):
        return any(is_varying(x) for x in k[1:])
    return k in VARYING
