"""SIMD lanes: W runs side by side, one per slot of a vector register.

A lane value is an LLVM vector ``<W x double>`` (``LaneVec``) or ``<W x i1>`` (``LaneMask``,
one boolean per run); lane arrays are C-ordered 2-D float64 arrays ``(entries, W)``, row i
holding entry i of every run of the block. The operations below are numba intrinsics on
those values: arithmetic, comparisons, selects, row loads and masked stores, and the
vector math of glibc's ``libmvec`` (``_ZGVeN8v_exp`` on AVX-512, ``_ZGVdN4v_exp`` on AVX2;
at most 4 ulp from the correctly rounded value). No part is written against them: the
vectorizer (:mod:`underact.simulation.vectorize`) rewrites a part's scalar hook into calls
of these operations.

:func:`lane_support` decides once per process whether the lane path can run here (x86-64
with AVX-512 or AVX2 and FMA, and a glibc ``libmvec`` with the vector exp, log, sin, cos and
pow) and why not otherwise; a function libmvec lacks (e.g. atanh before glibc 2.35) runs
lane by lane through the scalar libm, inside the vector code.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import platform
import threading
from dataclasses import dataclass

import numba
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic, models, register_model

from ..parts import FASTMATH

__all__ = ["LaneSupport", "lane_support", "lane_ops", "LaneVec", "LaneMask", "MATH_FUNCTIONS"]

_FLAGS = tuple(sorted(FASTMATH))  # the scalar parts' fast-math flags, on every vector op

# math functions of the vectorizer (the libmvec base names): name -> number of arguments
MATH_FUNCTIONS = {"exp": 1, "log": 1, "sin": 1, "cos": 1, "tan": 1, "atanh": 1, "tanh": 1,
                  "asinh": 1, "acosh": 1, "sinh": 1, "cosh": 1, "atan": 1, "asin": 1,
                  "acos": 1, "expm1": 1, "log1p": 1, "log2": 1, "log10": 1, "cbrt": 1,
                  "pow": 2, "atan2": 2, "hypot": 2}
_REQUIRED = ("exp", "log", "sin", "cos", "pow")


class LaneVec(types.Type):
    """W float64 values, one per run of a lane block."""

    def __init__(self, width: int):
        self.width = width
        super().__init__(name=f"LaneVec({width})")


class LaneMask(types.Type):
    """W booleans, one per run of a lane block."""

    def __init__(self, width: int):
        self.width = width
        super().__init__(name=f"LaneMask({width})")


@register_model(LaneVec)
class _VecModel(models.PrimitiveModel):
    def __init__(self, dmm, fe_type):
        super().__init__(dmm, fe_type, ir.VectorType(ir.DoubleType(), fe_type.width))


@register_model(LaneMask)
class _MaskModel(models.PrimitiveModel):
    def __init__(self, dmm, fe_type):
        super().__init__(dmm, fe_type, ir.VectorType(ir.IntType(1), fe_type.width))


PATH_NAMES = {1: "scalar", 4: "AVX2", 8: "AVX-512"}  # the engine paths, by runs per vector
LANE_WIDTHS = tuple(PATH_NAMES)


def path_name(lanes: int) -> str:
    """``scalar``, ``AVX2`` (4 runs per vector) or ``AVX-512`` (8)."""
    return PATH_NAMES[int(lanes)]


@dataclass(frozen=True)
class LaneSupport:
    """Whether the lane path runs here: ``width`` > 1 runs per vector, else ``reason``."""

    width: int
    reason: str
    isa: str = ""
    library: str = ""
    vector_math: tuple = ()  # the functions libmvec provides at this width
    widths: tuple = ()  # every lane width this machine runs (4 on AVX2, 4 and 8 on AVX-512)
    error: str = ""  # UNDERACT_LANES asks for what cannot run here: every simulation says so
    asked: bool = False  # the scalar path because UNDERACT_LANES asks for it (no warning)

    @property
    def available(self) -> bool:
        """True where the lane path runs (a width above 1)."""
        return self.width > 1

    def runs(self, lanes: int) -> bool:
        """Whether this machine runs the path of ``lanes`` runs per vector (1: scalar)."""
        return lanes == 1 or lanes in self.widths


_SUPPORT: LaneSupport | None = None
_SUPPORT_LOCK = threading.Lock()


def _variant(isa: str, width: int, name: str) -> str:
    return f"_ZGV{isa}N{width}{'v' * MATH_FUNCTIONS[name]}_{name}"


def lane_support() -> LaneSupport:
    """Probe the CPU and libmvec once; load libmvec into the process for the JIT."""
    global _SUPPORT
    with _SUPPORT_LOCK:
        if _SUPPORT is None:
            _SUPPORT = _probe()
        return _SUPPORT


ENV_VALUES = {"": None, "auto": None, "1": 1, "0": 1, "off": 1, "scalar": 1, "4": 4, "8": 8}


def _probe() -> LaneSupport:
    """What the CPU and libmvec run, narrowed by ``UNDERACT_LANES``: 1 (or ``scalar``)
    forces the scalar path, 4 the 4-wide (AVX2) path also on an AVX-512 CPU, 8 demands the
    8-wide one; a value this CPU cannot run makes every simulation an error, never a quiet
    fallback to another path."""
    env = os.environ.get("UNDERACT_LANES", "").strip().lower()
    if env not in ENV_VALUES:
        return LaneSupport(1, "UNDERACT_LANES is not valid", error=(
            f"UNDERACT_LANES: must be 1 (or scalar), 4, 8 or auto, got {env!r}"))
    want = ENV_VALUES[env]
    if want == 1:
        return LaneSupport(1, "UNDERACT_LANES asks for the scalar path", asked=True)
    found = _probe_cpu()
    if want is None or want in found.widths:
        if want == 4 and found.width == 8:  # the AVX2 path on an AVX-512 CPU
            return _probe_cpu(force_avx2=True)
        return found
    runs = ", ".join(map(str, found.widths)) if found.available else f"none ({found.reason})"
    return LaneSupport(1, f"UNDERACT_LANES={want} cannot run here", error=(
        f"UNDERACT_LANES: {want} runs per vector is not available on this CPU (lane widths "
        f"here: {runs}); unset it or choose 1 (scalar)"))


def _probe_cpu(force_avx2: bool = False) -> LaneSupport:
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        return LaneSupport(1, f"no vector math library on {platform.system()} "
                              f"{platform.machine()} (the lane path needs glibc's libmvec "
                              f"on x86-64)")
    import llvmlite.binding as llb

    feats = llb.get_host_cpu_features()
    if feats.get("avx512f", False) and not force_avx2:
        return _libmvec_support(8)
    if feats.get("avx2", False) and feats.get("fma", False):
        return _libmvec_support(4)
    return LaneSupport(1, "the CPU has neither AVX-512 nor AVX2 with FMA")


def _libmvec_support(width: int) -> LaneSupport:
    """The lane path of ``width`` runs per vector (4 AVX2, 8 AVX-512) as libmvec provides
    it, whatever this CPU runs: its library loaded for the JIT. What :func:`lane_support`
    returns once the CPU has the ISA; the tests build the AVX-512 path's code with it on
    CPUs without one (tests/simulation/test_avx512_build.py)."""
    import llvmlite.binding as llb

    isa = _isa(width)
    path = ctypes.util.find_library("mvec") or "libmvec.so.1"
    try:
        lib = ctypes.CDLL(path)
    except OSError:
        return LaneSupport(1, f"glibc's vector math library libmvec was not found ({path})")
    have = tuple(n for n in MATH_FUNCTIONS if hasattr(lib, _variant(isa, width, n)))
    missing = [n for n in _REQUIRED if n not in have]
    if missing:
        return LaneSupport(1, f"libmvec ({path}) lacks the {width}-wide "
                              f"{', '.join(missing)} (glibc older than 2.22?)")
    llb.load_library_permanently(path)  # the JIT resolves _ZGV* symbols from here
    widths = (4, 8) if width == 8 else (4,)
    return LaneSupport(width, "", isa=path_name(width), library=path, vector_math=have, widths=widths)


def _vector_functions(width: int) -> tuple:
    """The math functions libmvec provides at a width (``_ZGVdN4*`` AVX2, ``_ZGVeN8*``)."""
    support = lane_support()
    lib = ctypes.CDLL(support.library)
    return tuple(n for n in MATH_FUNCTIONS if hasattr(lib, _variant(_isa(width), width, n)))


def _isa(width: int) -> str:
    return "e" if width == 8 else "d"


# The engine runs a block of runs per call of a lane function: on the AVX2 path two 4-wide
# vectors (8 runs), on the AVX-512 path one 8-wide vector. The AVX2 path's code is latency-
# bound (chains of libmvec calls, of multiply-adds through the law): two independent vectors
# per instruction give the core twice the work to overlap, and the per-run time of a full RK4
# step fell from 606-634 to 496-525 ns (benchmarks/profile_lanes.py --vectors 1 against the
# default, docs/engine.md). Each lane
# computes the same operations either way: the bits are those of one vector per block
# (tests/simulation/test_lanes.py).
BLOCK_VECTORS = {4: 2, 8: 1}


def block_width(lanes: int) -> int:
    """Runs per block of the lane path of ``lanes`` runs per vector (8 on both paths)."""
    return lanes * BLOCK_VECTORS[lanes]


# --- the operations ----------------------------------------------------------------------------
_OPS: dict[tuple, dict] = {}


def lane_ops(width: int, vectors: int = 1) -> dict:
    """The lane operations on blocks of ``vectors`` vectors of ``width`` runs (the ISA of the
    path of ``width``: 4 AVX2, 8 AVX-512): name -> numba intrinsic or njit function, to be
    injected as globals ``V_<name>`` of a generated module. A block of two vectors is one
    LLVM vector of 2 width doubles, its math two calls of libmvec's width-wide functions."""
    if vectors not in (1, 2):
        raise ValueError(f"lanes: 1 or 2 vectors per block, got {vectors}")
    if (width, vectors) not in _OPS:
        _OPS[width, vectors] = _build_ops(width, vectors)
    return _OPS[width, vectors]


class _Ctx:
    """What the code generation of every lane operation needs for blocks of W runs (vectors
    of ``sub`` runs each, the ISA's width): the numba and LLVM types, and the conversions of
    scalar arguments to vectors."""

    def __init__(self, W: int, sub: int | None = None, store: str | None = None):
        self.W = W
        self.sub = sub or W
        self.isa = _isa(self.sub)
        # how mstore writes the lanes of a mask: the ISA's fast way unless asked (the tests
        # run the AVX-512 path's masked store on AVX2 CPUs too, where it lowers to vmaskmovpd)
        self.store = store or ("blend" if self.isa == "d" else "masked")
        if self.store not in ("blend", "masked"):
            raise ValueError(f"lanes: store must be 'blend' or 'masked', got {store!r}")
        self.vty, self.mty = LaneVec(W), LaneMask(W)
        self.dbl = ir.DoubleType()
        self.llv = ir.VectorType(self.dbl, W)
        self.llm = ir.VectorType(ir.IntType(1), W)
        self.iw = ir.IntType(W)
        self.ones = ir.Constant(self.llm, [1] * W)
        self.llsub = ir.VectorType(self.dbl, self.sub)

    def split(self, builder, x) -> list:
        """A block's vector as its ISA-wide vectors (itself for one vector per block)."""
        if self.W == self.sub:
            return [x]
        i32 = ir.IntType(32)
        return [builder.shuffle_vector(x, x, ir.Constant(ir.VectorType(i32, self.sub),
                                                         list(range(k, k + self.sub))))
                for k in range(0, self.W, self.sub)]

    def join(self, builder, parts: list):
        """The inverse of :meth:`split` for two vectors (or one)."""
        if len(parts) == 1:
            return parts[0]
        lo, hi = parts
        return builder.shuffle_vector(lo, hi, ir.Constant(ir.VectorType(ir.IntType(32), self.W),
                                                          list(range(self.W))))

    def _broadcast(self, builder, vec_ty, val):
        vec = ir.Constant(vec_ty, ir.Undefined)
        vec = builder.insert_element(vec, val, ir.Constant(ir.IntType(32), 0))
        return builder.shuffle_vector(vec, vec, ir.Constant(ir.VectorType(ir.IntType(32),
                                                                           self.W), [0] * self.W))

    def splat(self, builder, val, ty):
        """A scalar numba value of type ty as a vector of W doubles."""
        if isinstance(ty, LaneVec):
            return val
        if isinstance(ty, LaneMask):
            return builder.uitofp(val, self.llv)
        if isinstance(ty, types.Boolean):
            val = builder.uitofp(val, self.dbl)
        elif isinstance(ty, types.Integer):
            val = builder.sitofp(val, self.dbl) if ty.signed else builder.uitofp(val, self.dbl)
        elif ty != types.float64:
            val = builder.fpext(val, self.dbl) if ty == types.float32 else val
        return self._broadcast(builder, self.llv, val)

    def msplat(self, builder, val, ty):
        """A boolean as a mask of W lanes (a mask as itself)."""
        if isinstance(ty, LaneMask):
            return val
        if not isinstance(ty, types.Boolean):
            raise TypeError(f"lane mask from {ty}")
        return self._broadcast(builder, self.llm, val)

    def llvm_intrinsic(self, builder, name, x):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(self.llv, [self.llv]),
                                            f"llvm.{name}.v{self.W}f64")
        return builder.call(fn, [x])

    def row_pointer(self, context, builder, aryty, ary, row):
        """Row ``row`` of a lane array. Lane arrays are rows of W contiguous doubles (the
        engine makes them C-ordered (.., W) and slices their first axis only), so the row
        stride is the constant 8 W: no stride is read, and LLVM folds the offsets."""
        arr = context.make_array(aryty)(context, builder, ary)
        return builder.gep(builder.bitcast(arr.data, self.llv.as_pointer()), [row],
                           inbounds=True)


def _is_num(t) -> bool:
    return isinstance(t, (LaneVec, types.Number, types.Boolean))


def _is_maskish(t) -> bool:
    return isinstance(t, (LaneMask, types.Boolean))


def _is_lane_array(a) -> bool:
    return isinstance(a, types.Array) and a.ndim == 2 and a.dtype == types.float64


def _first_lane(c: _Ctx, b, v):
    """The index of the lowest set bit of the mask's bits v; 0 for no lane."""
    fn = cgutils.get_or_insert_function(b.module, ir.FunctionType(c.iw, [c.iw, ir.IntType(1)]),
                                        f"llvm.cttz.i{c.W}")
    tz = b.call(fn, [v, ir.Constant(ir.IntType(1), 0)])
    tz = b.select(b.icmp_unsigned("==", v, ir.Constant(c.iw, 0)), ir.Constant(c.iw, 0), tz)
    return b.zext(tz, ir.IntType(64))


# --- the registry: one line per operation of each family -------------------------------------
# emit(ctx, builder, *llvm values) -> llvm value
_BINARY = {  # (number, number) -> vector
    "add": lambda c, b, x, y: b.fadd(x, y, flags=_FLAGS),
    "sub": lambda c, b, x, y: b.fsub(x, y, flags=_FLAGS),
    "mul": lambda c, b, x, y: b.fmul(x, y, flags=_FLAGS),
    "div": lambda c, b, x, y: b.fdiv(x, y, flags=_FLAGS),
    # Python's min(a, b) is a unless b < a; max(a, b) is a unless b > a
    "min": lambda c, b, x, y: b.select(b.fcmp_ordered("<", y, x), y, x),
    "max": lambda c, b, x, y: b.select(b.fcmp_ordered(">", y, x), y, x),
}
_COMPARE = {  # (number, number) -> mask: (operator, ordered)
    "lt": ("<", True), "le": ("<=", True), "gt": (">", True), "ge": (">=", True),
    "eq": ("==", True), "ne": ("!=", False),  # Python: nan != nan
}
_UNARY = {  # number -> vector
    "neg": lambda c, b, x: b.fneg(x, flags=_FLAGS),
    "abs": lambda c, b, x: c.llvm_intrinsic(b, "fabs", x),
    "sqrt": lambda c, b, x: c.llvm_intrinsic(b, "sqrt", x),
    "floor": lambda c, b, x: c.llvm_intrinsic(b, "floor", x),
    "ceil": lambda c, b, x: c.llvm_intrinsic(b, "ceil", x),
    "trunc": lambda c, b, x: c.llvm_intrinsic(b, "trunc", x),  # Python's int() of a float
    "bc": lambda c, b, x: x,  # a number as a vector (broadcast)
}
_MASK_UNARY = {  # mask -> mask
    "mbc": lambda c, b, x: x,
    "mnot": lambda c, b, x: b.xor(x, c.ones),
}
_MASK_BINARY = {  # (mask, mask) -> mask
    "mand": lambda c, b, x, y: b.and_(x, y),
    "mor": lambda c, b, x, y: b.or_(x, y),
    "mandnot": lambda c, b, x, y: b.and_(x, b.xor(y, c.ones)),
}
_REDUCE = {  # the mask's bits (an integer of W bits) -> (a scalar, its type)
    "any": (lambda c, b, v: b.icmp_unsigned("!=", v, ir.Constant(c.iw, 0)), types.boolean),
    "first": (_first_lane, types.int64),
}
_SELECT = {  # select(m, a, b): a in the lanes of m, else b: (argument test, conversion, type)
    "select": (_is_num, "splat", "vty"),
    "mselect": (_is_maskish, "msplat", "mty"),
}
_SPECIAL: dict = {}  # name -> factory(ctx) -> intrinsic: the operations of their own shape


def _special(name: str):
    def register(factory):
        _SPECIAL[name] = factory
        return factory
    return register


# --- the families' factories -----------------------------------------------------------------
def _binary(c: _Ctx, emit):
    @intrinsic
    def op(typingctx, a, b):
        if not (_is_num(a) and _is_num(b)):
            return None

        def codegen(context, builder, sig, args):
            return emit(c, builder, c.splat(builder, args[0], sig.args[0]),
                        c.splat(builder, args[1], sig.args[1]))
        return c.vty(a, b), codegen
    return op


def _compare(c: _Ctx, opstr: str, ordered: bool):
    @intrinsic
    def op(typingctx, a, b):
        if not (_is_num(a) and _is_num(b)):
            return None

        def codegen(context, builder, sig, args):
            x = c.splat(builder, args[0], sig.args[0])
            y = c.splat(builder, args[1], sig.args[1])
            if ordered:
                return builder.fcmp_ordered(opstr, x, y)
            return builder.fcmp_unordered(opstr, x, y)
        return c.mty(a, b), codegen
    return op


def _unary(c: _Ctx, emit):
    @intrinsic
    def op(typingctx, a):
        if not _is_num(a):
            return None

        def codegen(context, builder, sig, args):
            return emit(c, builder, c.splat(builder, args[0], sig.args[0]))
        return c.vty(a), codegen
    return op


def _mask_unary(c: _Ctx, emit):
    @intrinsic
    def op(typingctx, a):
        if not _is_maskish(a):
            return None

        def codegen(context, builder, sig, args):
            return emit(c, builder, c.msplat(builder, args[0], sig.args[0]))
        return c.mty(a), codegen
    return op


def _mask_binary(c: _Ctx, emit):
    @intrinsic
    def op(typingctx, a, b):
        if not (_is_maskish(a) and _is_maskish(b)):
            return None

        def codegen(context, builder, sig, args):
            return emit(c, builder, c.msplat(builder, args[0], sig.args[0]),
                        c.msplat(builder, args[1], sig.args[1]))
        return c.mty(a, b), codegen
    return op


def _reduce(c: _Ctx, emit, restype):
    @intrinsic
    def op(typingctx, m):
        if not _is_maskish(m):
            return None

        def codegen(context, builder, sig, args):
            bitsv = builder.bitcast(c.msplat(builder, args[0], sig.args[0]), c.iw)
            return emit(c, builder, bitsv)
        return restype(m), codegen
    return op


def _selector(c: _Ctx, ok, conv_name: str, rty_name: str):
    conv, rty = getattr(c, conv_name), getattr(c, rty_name)

    @intrinsic
    def op(typingctx, m, a, b):
        if not (_is_maskish(m) and ok(a) and ok(b)):
            return None

        def codegen(context, builder, sig, args):
            return builder.select(c.msplat(builder, args[0], sig.args[0]),
                                  conv(builder, args[1], sig.args[1]),
                                  conv(builder, args[2], sig.args[2]))
        return rty(m, a, b), codegen
    return op


# --- the operations of their own shape ---------------------------------------------------------
@_special("isfinite")
def _isfinite(c: _Ctx):
    @intrinsic
    def isfinite(typingctx, a):
        if not _is_num(a):
            return None

        def codegen(context, builder, sig, args):
            x = c.llvm_intrinsic(builder, "fabs", c.splat(builder, args[0], sig.args[0]))
            # no fast-math flags: "one" is false for nan and for inf
            return builder.fcmp_ordered("!=", x, ir.Constant(c.llv, [math.inf] * c.W))
        return c.mty(a), codegen
    return isfinite


@_special("tofloat")
def _tofloat(c: _Ctx):
    @intrinsic
    def tofloat(typingctx, m):  # a mask as 1.0 / 0.0
        if not _is_maskish(m):
            return None

        def codegen(context, builder, sig, args):
            return builder.uitofp(c.msplat(builder, args[0], sig.args[0]), c.llv)
        return c.vty(m), codegen
    return tofloat


@_special("tomask")
def _tomask(c: _Ctx):
    @intrinsic
    def tomask(typingctx, a):  # Python truth of a number: a != 0
        if not _is_num(a):
            return None

        def codegen(context, builder, sig, args):
            x = c.splat(builder, args[0], sig.args[0])
            return builder.fcmp_unordered("!=", x, ir.Constant(c.llv, [0.0] * c.W))
        return c.mty(a), codegen
    return tomask


@_special("bits")
def _bits(c: _Ctx):
    @intrinsic
    def bits(typingctx, m):  # the mask as an integer, bit l = lane l
        if not isinstance(m, LaneMask):
            return None

        def codegen(context, builder, sig, args):
            v = builder.bitcast(args[0], ir.IntType(c.W))
            return builder.zext(v, ir.IntType(64))
        return types.int64(m), codegen
    return bits


@_special("mlane")
def _mlane(c: _Ctx):
    @intrinsic
    def mlane(typingctx, m, i):
        if not _is_maskish(m) or not isinstance(i, types.Integer):
            return None

        def codegen(context, builder, sig, args):
            idx = context.cast(builder, args[1], sig.args[1], types.int32)
            return builder.extract_element(c.msplat(builder, args[0], sig.args[0]), idx)
        return types.boolean(m, i), codegen
    return mlane


def _index32(builder, v):
    return builder.trunc(v, ir.IntType(32)) if v.type.width > 32 else v


@_special("lane")
def _lane(c: _Ctx):
    @intrinsic
    def lane(typingctx, a, i):  # float value of lane i
        if not isinstance(a, LaneVec) or not isinstance(i, types.Integer):
            return None

        def codegen(context, builder, sig, args):
            return builder.extract_element(args[0], _index32(builder, args[1]))
        return types.float64(a, i), codegen
    return lane


@_special("insert")
def _insert(c: _Ctx):
    @intrinsic
    def insert(typingctx, a, i, x):
        if not isinstance(a, LaneVec) or not isinstance(i, types.Integer) or not _is_num(x):
            return None

        def codegen(context, builder, sig, args):
            val = context.cast(builder, args[2], sig.args[2], types.float64)
            return builder.insert_element(args[0], val, _index32(builder, args[1]))
        return c.vty(a, i, x), codegen
    return insert


@_special("minsert")
def _minsert(c: _Ctx):
    @intrinsic
    def minsert(typingctx, a, i, x):
        if not isinstance(a, LaneMask) or not isinstance(i, types.Integer) \
                or not isinstance(x, types.Boolean):
            return None

        def codegen(context, builder, sig, args):
            return builder.insert_element(args[0], args[2], _index32(builder, args[1]))
        return c.mty(a, i, x), codegen
    return minsert


@_special("load")
def _load(c: _Ctx):
    @intrinsic
    def load(typingctx, arr, row):
        """Row ``row`` of a lane array: entry ``row`` of every run."""
        if not _is_lane_array(arr) or not isinstance(row, types.Integer):
            return None

        def codegen(context, builder, sig, args):
            row_ = context.cast(builder, args[1], sig.args[1], types.int64)
            ptr = c.row_pointer(context, builder, sig.args[0], args[0], row_)
            return builder.load(ptr, align=8)
        return c.vty(arr, row), codegen
    return load


@_special("mstore")
def _mstore(c: _Ctx):
    @intrinsic
    def mstore(typingctx, arr, row, val, m):
        """Row ``row`` of a lane array := val, in the lanes of mask m only (the other
        lanes' entries keep their values). With 4 lanes (AVX2) a load, a blend and a store
        of the whole row (a block's rows are its own: no other thread writes them); with 8
        (AVX-512) LLVM's masked store, one fast instruction there. AVX2's masked store is a
        microcoded vmaskmovpd on AMD's Zen cores: on the benchmark loop the blend made the
        lane path about 1.3x faster there (benchmarks/compare_commits.py, docs/engine.md)."""
        if not (_is_lane_array(arr) and isinstance(row, types.Integer) and _is_num(val)
                and _is_maskish(m)):
            return None

        def codegen(context, builder, sig, args):
            row_ = context.cast(builder, args[1], sig.args[1], types.int64)
            ptr = c.row_pointer(context, builder, sig.args[0], args[0], row_)
            v = c.splat(builder, args[2], sig.args[2])
            mk = c.msplat(builder, args[3], sig.args[3])
            if c.store == "blend":  # AVX2: load the row, blend, store it whole
                old = builder.load(ptr, align=8)
                # an empty asm hides that old is the row itself, or LLVM folds the blend
                # and the store back into the slow masked store (one per 4-wide register)
                old = c.join(builder, [builder.asm(ir.FunctionType(c.llsub, [c.llsub]), "",
                                                   "=x,0", [h], side_effect=False)
                                       for h in c.split(builder, old)])
                builder.store(builder.select(mk, v, old), ptr, align=8)
            else:  # AVX-512: LLVM's masked store, one fast instruction there
                fnty = ir.FunctionType(ir.VoidType(), [c.llv, c.llv.as_pointer(),
                                                       ir.IntType(32), c.llm])
                fn = cgutils.get_or_insert_function(builder.module, fnty,
                                                    f"llvm.masked.store.v{c.W}f64.p0")
                builder.call(fn, [v, ptr, ir.Constant(ir.IntType(32), 8), mk])
            return context.get_dummy_value()
        return types.none(arr, row, val, m), codegen
    return mstore


def _vector_math(c: _Ctx, name: str, nargs: int):
    """libmvec's vector ``name`` (the symbol of the block's ISA and vector width)."""
    sym = _variant(c.isa, c.sub, name)

    def codegen(context, builder, sig, llargs):
        xs = [c.splat(builder, v, t) for v, t in zip(llargs, sig.args, strict=True)]
        fn = cgutils.get_or_insert_function(builder.module,
                                            ir.FunctionType(c.llsub, [c.llsub] * nargs), sym)
        if c.W == c.sub:
            return builder.call(fn, xs)
        parts = zip(*(c.split(builder, x) for x in xs), strict=True)  # one call per vector
        return c.join(builder, [builder.call(fn, list(p)) for p in parts])

    if nargs == 1:
        @intrinsic
        def op(typingctx, a):
            return (c.vty(a), codegen) if _is_num(a) else None
    else:
        @intrinsic
        def op(typingctx, a, b):
            return (c.vty(a, b), codegen) if _is_num(a) and _is_num(b) else None
    return op


def _build_ops(width: int, vectors: int = 1, store: str | None = None) -> dict:
    """Every lane operation for blocks of ``vectors`` vectors of ``width`` runs, from the
    registry's tables: each family's factory once per entry, then libmvec's vector math (or
    lane by lane where libmvec lacks a function) and the composite operations. ``store``:
    mstore's way, "blend" or "masked" (default: the ISA's, as :class:`_Ctx` says)."""
    support = lane_support()
    if width not in support.widths:
        raise ValueError(f"lanes: {width} runs per vector is not available here "
                         f"({support.reason or 'widths ' + str(support.widths)})")
    c = _Ctx(width * vectors, width, store)
    W = c.W
    ops: dict = {}
    ops.update({n: _binary(c, e) for n, e in _BINARY.items()})
    ops.update({n: _compare(c, o, ordered) for n, (o, ordered) in _COMPARE.items()})
    ops.update({n: _unary(c, e) for n, e in _UNARY.items()})
    ops.update({n: _mask_unary(c, e) for n, e in _MASK_UNARY.items()})
    ops.update({n: _mask_binary(c, e) for n, e in _MASK_BINARY.items()})
    ops.update({n: _reduce(c, e, r) for n, (e, r) in _REDUCE.items()})
    ops.update({n: _selector(c, *spec) for n, spec in _SELECT.items()})
    ops.update({n: make(c) for n, make in _SPECIAL.items()})
    have = _vector_functions(width)
    ops.update({n: _vector_math(c, n, k) for n, k in MATH_FUNCTIONS.items() if n in have})
    ops.update(_scalar_math(W, ops, [n for n in MATH_FUNCTIONS if n not in ops]))
    ops.update(_composite(W, ops))
    ops.update(_per_run_rows(W, ops))
    if "log1p" in have:
        ops["atanh"] = _atanh_log1p(ops)
    return ops


def _atanh_log1p(ops: dict):
    """atanh(x) = sign(x) log1p(2|x| / (1 - |x|)) / 2, glibc's own formula for its scalar
    atanh, on libmvec's vector log1p: 0.62-0.84 of the time of libmvec's own vector atanh
    on AVX2 (15-20 ns against 23-25; ``python benchmarks/power_cost.py``). |x| keeps the
    argument of log1p away from -1, where its rounding would show; within 3 ulp of numpy's
    arctanh over (-1, 1) (tests/simulation/test_lane_ops.py)."""
    V_abs, V_mul, V_add, V_sub, V_div, V_log1p, V_lt, V_select, V_neg = (
        ops["abs"], ops["mul"], ops["add"], ops["sub"], ops["div"], ops["log1p"], ops["lt"],
        ops["select"], ops["neg"])

    @numba.njit(_nrt=False)
    def atanh(x):
        t = V_abs(x)
        r = V_mul(0.5, V_log1p(V_div(V_add(t, t), V_sub(1.0, t))))
        return V_select(V_lt(x, 0.0), V_neg(r), r)

    return atanh


def _scalar_math(W: int, ops: dict, names: list) -> dict:
    """Lane-by-lane versions of the math functions libmvec lacks."""
    out = {}
    V_lane, V_insert, V_bc = ops["lane"], ops["insert"], ops["bc"]
    for name in names:
        f = getattr(math, name)
        if MATH_FUNCTIONS[name] == 1:
            def make1(f=f):
                @numba.njit(_nrt=False)
                def op(a):
                    v = V_bc(a)
                    r = V_bc(0.0)
                    for i in range(W):
                        r = V_insert(r, i, f(V_lane(v, i)))
                    return r
                return op
            out[name] = make1()
        else:
            def make2(f=f):
                @numba.njit(_nrt=False)
                def op(a, b):
                    va = V_bc(a)
                    vb = V_bc(b)
                    r = V_bc(0.0)
                    for i in range(W):
                        r = V_insert(r, i, f(V_lane(va, i), V_lane(vb, i)))
                    return r
                return op
            out[name] = make2()
    return out


def _composite(W: int, ops: dict) -> dict:  # noqa: C901 (one table of composite operations)
    """Operations written in terms of the intrinsics: uniform values, gathers and scatters,
    floor division and modulo."""
    V_bits, V_lane, V_insert, V_bc = ops["bits"], ops["lane"], ops["insert"], ops["bc"]
    V_mbc, V_load, V_eq, V_mand, V_mnot = (ops["mbc"], ops["load"], ops["eq"], ops["mand"],
                                           ops["mnot"])
    V_floor, V_sub, V_mul, V_div, V_mstore = (ops["floor"], ops["sub"], ops["mul"],
                                              ops["div"], ops["mstore"])
    jit = numba.njit(_nrt=False)

    first = ops["first"]

    @jit
    def differs(v, x, m):
        """True when a lane of m holds another value than x."""
        return V_bits(V_mand(m, V_mnot(V_eq(v, x)))) != 0

    @jit
    def uni(a, m, nu):
        """The value of a varying number that the code needs uniform (a loop bound, a slice):
        its value in the first lane of m; nu[0] = 1 when another lane of m differs (the
        block is then run again on the scalar path)."""
        v = V_bc(a)
        x = V_lane(v, first(m))
        if differs(v, x, m):
            nu[0] = 1.0
        return x

    @jit
    def loadi(arr, idx, m):
        """arr[idx] for a varying index: one row load when every lane of m has the same
        index, else a gather of the lanes of m (the others are 0 and never used)."""
        iv = V_bc(idx)
        i0 = V_lane(iv, first(m))
        if not differs(iv, i0, m):
            return V_load(arr, int(i0))
        b = V_bits(V_mbc(m))
        r = V_bc(0.0)
        for lane_ in range(W):
            if (b >> lane_) & 1:
                r = V_insert(r, lane_, arr[int(V_lane(iv, lane_)), lane_])
        return r

    @jit
    def mstorei(arr, idx, val, m):
        """arr[idx] := val in the lanes of m, for a varying index."""
        iv = V_bc(idx)
        i0 = V_lane(iv, first(m))
        if not differs(iv, i0, m):
            V_mstore(arr, int(i0), val, m)
            return
        v = V_bc(val)
        b = V_bits(V_mbc(m))
        for lane_ in range(W):
            if (b >> lane_) & 1:
                arr[int(V_lane(iv, lane_)), lane_] = V_lane(v, lane_)

    @jit
    def floordiv(a, b):
        return V_floor(V_div(a, b))

    @jit
    def mod(a, b):  # Python's float %: the sign of b
        return V_sub(a, V_mul(V_floor(V_div(a, b)), b))

    return {"uni": uni, "loadi": loadi, "mstorei": mstorei, "floordiv": floordiv, "mod": mod}


def _per_run_rows(W: int, ops: dict) -> dict:  # noqa: C901 (one table of row operations)
    """Loads and stores of per-run rows: r is a table's rows of the block's runs, lane l its
    row l (the lanes of m are rows of r), and each lane reads or writes its own row at its
    own index (the run loop's samples and meta row)."""
    V_bits, V_lane, V_insert, V_bc, V_mbc = (ops["bits"], ops["lane"], ops["insert"],
                                             ops["bc"], ops["mbc"])
    jit = numba.njit(_nrt=False)

    @jit
    def rload(r, idx, m):
        """r[l, idx_l] in each lane l of m (0 in the others)."""
        iv = V_bc(idx)
        b = V_bits(V_mbc(m))
        out = V_bc(0.0)
        for lane_ in range(W):
            if (b >> lane_) & 1:
                out = V_insert(out, lane_, r[lane_, int(V_lane(iv, lane_))])
        return out

    @jit
    def rload2(r, i, j, m):
        """r[l, i_l, j_l] in each lane l of m (0 in the others)."""
        iv, jv = V_bc(i), V_bc(j)
        b = V_bits(V_mbc(m))
        out = V_bc(0.0)
        for lane_ in range(W):
            if (b >> lane_) & 1:
                out = V_insert(out, lane_, r[lane_, int(V_lane(iv, lane_)),
                                             int(V_lane(jv, lane_))])
        return out

    @jit
    def rstore(r, idx, val, m):
        """r[l, idx_l] := val_l in each lane l of m."""
        iv, v = V_bc(idx), V_bc(val)
        b = V_bits(V_mbc(m))
        for lane_ in range(W):
            if (b >> lane_) & 1:
                r[lane_, int(V_lane(iv, lane_))] = V_lane(v, lane_)

    @jit
    def rstore2(r, i, j, val, m):
        """r[l, i_l, j_l] := val_l in each lane l of m."""
        iv, jv, v = V_bc(i), V_bc(j), V_bc(val)
        b = V_bits(V_mbc(m))
        for lane_ in range(W):
            if (b >> lane_) & 1:
                r[lane_, int(V_lane(iv, lane_)), int(V_lane(jv, lane_))] = V_lane(v, lane_)

    return {"rload": rload, "rload2": rload2, "rstore": rstore, "rstore2": rstore2}


# --- the machine's limit ------------------------------------------------------------------------
_PEAK_CODE = '''
@numba.njit(parallel=True, fastmath={{"contract", "reassoc", "nsz", "arcp"}}, _nrt=False)
def fma_peak(n, out):
    for c in numba.prange(out.shape[0]):
        m = V_bc(0.9999999 + 1e-12 * c)
        b = V_bc(1e-9)
{init}
        for _ in range(n):
{body}
        out[c] = V_lane({total}, 0)
'''


def fp64_peak(threads: int | None = None, seconds: float = 0.5, repeats: int = 5) -> dict:
    """Measured FP64 peak of this machine's cores: independent chains of vector fused
    multiply-adds (16 in flight per thread, to cover the FMA latency on every port), on as
    many threads as numba uses; the best of ``repeats`` timings of about ``seconds`` each (a
    peak is a maximum: a host that takes the cores away for part of one timing would
    otherwise lower it, and raise every fraction of it). Returns flops per second in all
    and per thread, the width and the thread count."""
    import time

    import numpy as np

    support = lane_support()
    W = support.width if support.available else 0
    if not W:
        return {"flops_per_s": float("nan"), "per_thread": float("nan"), "width": 1,
                "threads": 0, "note": support.reason}
    threads = threads or numba.get_num_threads()
    chains = 16
    g = {f"V_{k}": v for k, v in lane_ops(W).items()}
    g["numba"] = numba
    src = _PEAK_CODE.format(
        init="\n".join(f"        a{i} = V_bc(1.0 + 1e-3 * {i})" for i in range(chains)),
        body="\n".join(f"            a{i} = V_add(V_mul(a{i}, m), b)" for i in range(chains)),
        total=_sum_code(chains))
    exec(compile(src, "<fp64 peak>", "exec"), g)
    out = np.zeros(threads)
    g["fma_peak"](10, out)  # compile
    n = 1000
    while True:
        t0 = time.perf_counter()
        g["fma_peak"](n, out)
        wall = time.perf_counter() - t0
        if wall > seconds or n > 1 << 34:
            break
        n *= 4
    for _ in range(repeats - 1):
        t0 = time.perf_counter()
        g["fma_peak"](n, out)
        wall = min(wall, time.perf_counter() - t0)
    flops = 2.0 * W * chains * n * threads / wall
    return {"flops_per_s": flops, "per_thread": flops / threads, "width": W,
            "threads": threads, "note": f"{chains} chains of {W}-wide FMA per thread"}


def _sum_code(k: int) -> str:
    out = "a0"
    for i in range(1, k):
        out = f"V_add({out}, a{i})"
    return out
