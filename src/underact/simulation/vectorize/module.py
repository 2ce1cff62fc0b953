"""The lane versions of the hooks one kernel uses (:class:`LaneModule`), generated once per
process and width in a shared namespace."""

from __future__ import annotations

import ast
import inspect
import math
import textwrap
from dataclasses import dataclass, field

from ..lanes import lane_ops
from .kinds import Kind, Unsupported
from .lowering import _Lowering

__all__ = ["LaneModule", "read_hook"]


def read_hook(py, *, source: str | None = None, globals_: dict | None = None):
    """A hook's Python function as a reader of its source sees it: (its ``def`` as a syntax
    tree, the names it reads, as its module and closure bind them, and its source). The
    vectorizer and the C translator (:mod:`underact.export.translate`) both start here.
    Raises Unsupported where there is no source or no function in it."""
    if source is None:
        try:
            source = textwrap.dedent(inspect.getsource(py))
        except (OSError, TypeError) as exc:
            raise Unsupported(f"no source for {py.__qualname__}") from exc
    g = dict(py.__globals__) if globals_ is None else globals_
    if py.__closure__:
        g.update({n: c.cell_contents for n, c in
                  zip(py.__code__.co_freevars, py.__closure__, strict=True)})
    tree = ast.parse(source)
    fdef = next((n for n in tree.body if isinstance(n, ast.FunctionDef)), None)
    if fdef is None:
        raise Unsupported(f"no function definition in the source of {py.__qualname__}")
    return fdef, g, source


class _Shared:
    """Every lane function generated in this process for one width (and number of vectors
    per block), compiled once and shared by every kernel that calls it (a hook's lane
    version does not depend on the combination it sits in)."""

    def __init__(self, width: int, vectors: int = 1):
        self.ns = {f"V_{k}": v for k, v in lane_ops(width, vectors).items()}
        self.ns.update({"math": math, "W": width * vectors})
        import numba

        self.ns["numba"] = numba
        # (id(py), kinds) -> (name, ret, py): py is kept so that its id is never reused
        self.functions: dict = {}
        self.info: dict = {}  # name -> (source, fallbacks, vectorized, callees)


_SHARED: dict[tuple, _Shared] = {}


def _shared(width: int, vectors: int) -> _Shared:
    if (width, vectors) not in _SHARED:
        _SHARED[width, vectors] = _Shared(width, vectors)
    return _SHARED[width, vectors]


def _plain(k):
    """A kind (or a tuple of kinds) as plain strings: what names are digested from."""
    if isinstance(k, tuple):
        return tuple(_plain(x) for x in k)
    return str(k) if isinstance(k, Kind) else k


def _digest(*parts) -> str:
    import hashlib

    return hashlib.sha256("\x00".join(str(_plain(p)) for p in parts).encode()).hexdigest()[:12]


@dataclass
class LaneModule:
    """The lane versions of the hooks one kernel uses: their names, source and globals.

    The functions themselves live in a namespace shared by every kernel of this width in the
    process; a function's name is a digest of its generated source, so the same hook gives
    the same name (and the same kernel file) in every process."""

    width: int
    vectors: int = 1  # vectors of ``width`` runs per block (the lane functions' W is the product)
    used: list = field(default_factory=list)  # names of the functions this kernel calls
    fallbacks: list = field(default_factory=list)  # "name: reason" of calls run lane by lane
    vectorized: list = field(default_factory=list)  # the hooks rewritten

    def __post_init__(self):
        self.shared = _shared(self.width, self.vectors)

    @property
    def globals(self) -> dict:
        """The namespace of the lane functions (shared by every kernel of this width)."""
        return self.shared.ns

    def _use(self, name: str):
        if name in self.used:
            return
        src, fallbacks, vectorized, callees = self.shared.info[name]
        for c in callees:
            self._use(c)
        self.used.append(name)
        for f in fallbacks:
            if f not in self.fallbacks:
                self.fallbacks.append(f)
        if vectorized and vectorized not in self.vectorized:  # a hook (not the loop's own)
            self.vectorized.append(vectorized)

    def function(self, func, kinds: tuple, *, source: str | None = None,
                 globals_: dict | None = None, name: str | None = None,
                 work: tuple = (), inline: bool = False):
        """The lane version of ``func`` (a numba dispatcher or Python function) for argument
        kinds ``kinds``: (its name, its return kind). ``work`` names lane-array arguments
        whose entries no lane reads once it has returned (work arrays): a store into one
        outside any varying branch writes every lane, unmasked. ``inline``: compiled into
        its caller (numba's ``inline="always"``), never on its own (the kernel's run loop,
        called from one place).
        Raises Unsupported."""
        py = getattr(func, "py_func", func)
        key = (id(py), tuple(kinds), tuple(work), inline)
        sh = self.shared
        if key in sh.functions:
            lname, ret, _ = sh.functions[key]
            if ret is None:
                raise Unsupported(f"{py.__qualname__}: recursion")
            self._use(lname)
            return lname, ret
        fdef, g, _ = read_hook(py, source=source, globals_=globals_)
        base = name or (py.__name__.lstrip("_") or "f")
        placeholder = f"{base}__LANE"
        sh.functions[key] = (placeholder, None, py)  # recursion guard
        n_fb, n_used = len(self.fallbacks), len(self.used)
        try:
            low = _Lowering(self, fdef, tuple(kinds), g, placeholder, py.__qualname__,
                            work=tuple(work), inline=inline)
            src, ret = low.generate()
        except Exception:
            del sh.functions[key]
            raise
        blk = self.width if self.vectors == 1 else f"{self.width}x{self.vectors}"
        lname = f"{base}__{_digest(src, kinds, None, blk)}"  # None: the names as before
        src = src.replace(f"def {placeholder}(", f"def {lname}(")
        sh.functions[key] = (lname, ret, py)
        if lname not in sh.info:
            callees = tuple(self.used[n_used:])
            own = tuple(self.fallbacks[n_fb:])
            # the run loop and a kernel's own functions are not parts' hooks
            machinery = py.__globals__.get("__kernel_machinery__", False)
            label = f"{py.__module__}.{py.__qualname__}" if py.__module__ and not machinery \
                else ""
            sh.info[lname] = (src, own, label, callees)
            exec(compile(src, f"<lane version of {py.__qualname__}>", "exec"), sh.ns)
        self._use(lname)
        return lname, ret

    def source(self) -> str:
        """The source of the lane functions this kernel uses, callees first."""
        return "\n\n".join(self.shared.info[n][0] for n in self.used)

    def inject(self, obj, base: str) -> str:
        """A global name for a Python object (a scalar hook called lane by lane)."""
        py = getattr(obj, "py_func", obj)
        name = f"G_{base}_{_digest(py.__module__, py.__qualname__)}"
        self.shared.ns.setdefault(name, obj)
        return name
