"""The C translator: a part's scalar hook, rewritten as a C99 function.

The hooks are written once, as scalar numba code (:mod:`underact.parts`); the engine
compiles them, the vectorizer (:mod:`underact.simulation.vectorize`) rewrites them for SIMD
lanes, and this module writes them as C, from the same Python source read as a syntax tree
(as the vectorizer reads it: the hook's own globals, its layout constants and the other
hooks it calls: both start from :func:`underact.simulation.vectorize.module.read_hook`). A
construct it cannot write is an :class:`Unsupported` error (the vectorizer's) that names the
hook, the construct and its file and line: unlike the vectorizer's, there is no fallback.

The types of a hook's values are inferred over the whole function (a fixed point, as the
vectorizer infers its kinds), from the types of its arguments at its call site:

=======  ==============================================================================
type     C
=======  ==============================================================================
``i``    ``int``: loop counters, ``int(...)``, layout offsets, integer literals
``d``    ``double``
``b``    ``int`` holding 0 or 1 (comparisons, ``and``/``or``/``not``)
``a``    an array: ``double *name`` and its length ``int name_n`` (a view ``a[i:j]`` is a
         pointer and a length; ``a.shape[0]`` is the length); ``const`` where the
         function and its callees never write it
tuple    a function returning a tuple writes it through pointers (``*out0``, ...), and
         its call must unpack it (``a, b = f(...)``)
=======  ==============================================================================

Each hook gets one C function per combination of its arguments' types (its name says
which, where there is more than one). Python's semantics are kept where C's differ:
``/`` divides as doubles, ``//`` and ``%`` round towards minus infinity, ``min`` and
``max`` return the first argument on a tie, ``x ** y`` is ``pow``. The hook's docstring and
its comments come along as C comments (the equations of the paper they cite with them).
"""

from __future__ import annotations

import ast
import builtins
import inspect
import io
import math
import re
import tokenize

from ..simulation.vectorize import Unsupported
from ..simulation.vectorize.module import read_hook

__all__ = ["Unsupported", "CModule", "C_HELPERS"]



I, D, B, A = "i", "d", "b", "a"
SCALARS = (I, D, B)

# math (and numpy's ufunc) names -> C99 <math.h>
_MATH = {
    "sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin", "acos": "acos", "atan": "atan",
    "atan2": "atan2", "sinh": "sinh", "cosh": "cosh", "tanh": "tanh", "asinh": "asinh",
    "acosh": "acosh", "atanh": "atanh", "exp": "exp", "expm1": "expm1", "log": "log",
    "log1p": "log1p", "log10": "log10", "log2": "log2", "sqrt": "sqrt", "pow": "pow",
    "hypot": "hypot", "fabs": "fabs", "floor": "floor", "ceil": "ceil", "trunc": "trunc",
    "copysign": "copysign", "fmod": "fmod",
    # numpy spellings
    "arcsin": "asin", "arccos": "acos", "arctan": "atan", "arctan2": "atan2",
    "arcsinh": "asinh", "arccosh": "acosh", "arctanh": "atanh", "absolute": "fabs",
    "power": "pow", "isfinite": "isfinite",
}
_MATH_CONST = {"pi": math.pi, "e": math.e, "tau": math.tau, "inf": math.inf}

# C's reserved words and the <math.h> names a local must not shadow
_RESERVED = {
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else",
    "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long", "register",
    "restrict", "return", "short", "signed", "sizeof", "static", "struct", "switch",
    "typedef", "union", "unsigned", "void", "volatile", "while", "_Bool", "_Complex",
    "_Imaginary", "abs", "isfinite", "isnan", "isinf", "signbit", "main", "NAN", "INFINITY",
} | set(_MATH.values())

# the inline helpers the generated code may call (Python's semantics where C's differ)
C_HELPERS = """\
/* Python's semantics where C's differ: floor division and modulo round towards minus
   infinity; min and max return their first argument on a tie. */
static inline int ua_ifloordiv(int a, int b) {
    int q = a / b;
    return (a % b != 0 && ((a < 0) != (b < 0))) ? q - 1 : q;
}
static inline int ua_imod(int a, int b) {
    int r = a % b;
    return (r != 0 && ((r < 0) != (b < 0))) ? r + b : r;
}
static inline double ua_fmod(double a, double b) {
    double r = fmod(a, b);
    return (r != 0.0 && ((r < 0.0) != (b < 0.0))) ? r + b : r;
}
static inline int ua_iabs(int a) { return a < 0 ? -a : a; }
static inline double ua_fmin(double a, double b) { return b < a ? b : a; }
static inline double ua_fmax(double a, double b) { return b > a ? b : a; }
static inline int ua_imin(int a, int b) { return b < a ? b : a; }
static inline int ua_imax(int a, int b) { return b > a ? b : a; }
"""


def _join(a, b, where: str):
    """The type of a variable assigned values of types a and b."""
    if a is None:
        return b
    if b is None or a == b:
        return a
    if isinstance(a, tuple) or isinstance(b, tuple) or A in (a, b):
        raise Unsupported(f"{where}: a variable holds both {a} and {b}")
    if D in (a, b):
        return D
    return I  # i and b


def _literal(v) -> str:
    """A Python constant as a C literal (doubles to 17 significant digits: exact)."""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, int):
        if abs(v) >= 2**31:
            raise Unsupported(f"integer constant {v} beyond C's int")
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "NAN"
        if math.isinf(v):
            return "INFINITY" if v > 0 else "(-INFINITY)"
        r = repr(v)
        return r if any(c in r for c in ".en") else r + ".0"
    raise Unsupported(f"a constant of type {type(v).__name__}")


def _comment(text: str, ind: str) -> list[str]:
    text = text.replace("*/", "* /")
    lines = text.strip("\n").splitlines() or [""]
    if len(lines) == 1:
        return [f"{ind}/* {lines[0].strip()} */"]
    return [f"{ind}/*"] + [f"{ind} * {ln}".rstrip() for ln in lines] + [f"{ind} */"]


class CModule:
    """The C functions one export uses: each hook's translation per argument types,
    callees first. ``prefix`` starts every function's name."""

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.functions: dict = {}  # (id(py), types) -> (name, ret, written, py)
        self.sources: dict[str, tuple] = {}  # name -> (C source, the names it calls)
        self.names: set[str] = set()
        self.defines: dict[str, int] = {}

    def function(self, func, types: tuple):
        """The C version of ``func`` (a hook, i.e. a numba dispatcher, or a Python function)
        for argument types ``types``: (its C name, its return type, the indices of the array
        arguments it writes). Raises :class:`Unsupported`."""
        py = getattr(func, "py_func", func)
        key = (id(py), tuple(types))
        if key in self.functions:
            name, ret, written, _ = self.functions[key]
            if ret is _PENDING:
                raise Unsupported(f"{py.__qualname__}: recursion")
            return name, ret, written
        fdef, g, source = read_hook(py)
        name = self._name(py, types)
        self.functions[key] = (name, _PENDING, (), py)
        try:
            fn = _Function(self, fdef, tuple(types), g, name, f"{py.__module__}.{py.__qualname__}",
                           source, (inspect.getsourcefile(py), py.__code__.co_firstlineno))
            src, ret, written, callees = fn.generate()
        except Exception:
            del self.functions[key]
            self.names.discard(name)
            raise
        self.functions[key] = (name, ret, written, py)
        self.sources[name] = (src, callees)
        return name, ret, written

    def define(self, name: str, value: int) -> str:
        """A named integer constant (a packed layout's index): its macro's name."""
        macro = re.sub(r"\W", "_", f"{self.prefix}_{name}").upper()
        if self.defines.get(macro, value) != value:
            raise Unsupported(f"two values for the constant {macro}")
        self.defines[macro] = value
        return macro

    def defines_source(self) -> str:
        """The #defines of the named constants the functions use."""
        return "\n".join(f"#define {k} {v}" for k, v in sorted(self.defines.items(),
                                                                key=lambda kv: (kv[0], kv[1])))

    def _name(self, py, types) -> str:
        mod = py.__module__.rsplit(".", 1)[-1]
        base = re.sub(r"\W", "_", f"{self.prefix}_{mod}_{py.__name__.lstrip('_')}")
        base = re.sub(r"_+", "_", base)
        name, k = base, 1
        while name in self.names:
            k += 1
            name = f"{base}_{k}"
        self.names.add(name)
        return name

    def source(self, roots) -> str:
        """The C source of the functions ``roots`` (names) and of those they call, callees
        first (a specialisation the type inference tried and dropped is not written)."""
        order: list[str] = []

        def visit(n):
            if n in order:
                return
            for c in self.sources[n][1]:
                visit(c)
            order.append(n)

        for r in roots:
            visit(r)
        return "\n\n".join(self.sources[n][0] for n in order)


_PENDING = object()


class _Function:
    """One hook's translation: the type inference (run dry until the types settle), then
    the code in one more pass."""

    def __init__(self, mod: CModule, fdef: ast.FunctionDef, types: tuple, g: dict, name: str,
                 qualname: str, source: str, origin: tuple = (None, 1)):
        self.mod, self.fdef, self.g, self.name, self.qualname = mod, fdef, g, name, qualname
        self.origin = origin  # (file, the first line of the function's source)
        self.params = [a.arg for a in fdef.args.args]
        if fdef.args.vararg or fdef.args.kwarg or fdef.args.kwonlyargs or fdef.args.defaults:
            raise Unsupported(f"{qualname}: only plain positional arguments")
        if len(types) != len(self.params):
            raise Unsupported(f"{qualname}: called with {len(types)} arguments, takes "
                              f"{len(self.params)}")
        self.types: dict = dict(zip(self.params, types, strict=True))
        self.ret = None
        self.roots: dict[str, set] = {p: {p} for p, t in self.types.items() if t == A}
        self.written: set[str] = set()
        self.dry = True
        self.lines: list[str] = []
        self.assigned = {n.id for n in ast.walk(fdef) if isinstance(n, ast.Name)
                         and isinstance(n.ctx, ast.Store)}
        self.comments = self._comments(source)
        self.emitted: set[int] = set()
        self.callees: list[str] = []  # the C functions the final pass calls

    # --- helpers --------------------------------------------------------------------------
    def where(self, node=None) -> str:
        line = getattr(node, "lineno", None)
        if not line:
            return self.qualname
        path, first = self.origin
        import os

        return f"{self.qualname} ({os.path.basename(path or '?')} line {first + line - 1})"

    def fail(self, node, what: str):
        raise Unsupported(f"{self.where(node)}: {what}")

    @staticmethod
    def _comments(source: str) -> dict[int, str]:
        out = {}
        try:
            for tok in tokenize.generate_tokens(io.StringIO(source).readline):
                if tok.type == tokenize.COMMENT:
                    out[tok.start[0]] = tok.string.lstrip("#").strip()
        except tokenize.TokenError:  # pragma: no cover - the source parsed already
            pass
        return out

    def glob(self, node, name: str):
        if name in self.g:
            return self.g[name]
        if hasattr(builtins, name):
            return getattr(builtins, name)
        self.fail(node, f"unknown name {name!r}")

    def const_of(self, node):  # noqa: PLR0911 (one return per kind of global expression)
        """The value of a global expression (a constant, a layout index) or None."""
        if isinstance(node, ast.Name):
            if node.id in self.types or node.id in self.assigned:
                return None
            return self.glob(node, node.id)
        if isinstance(node, ast.Attribute):
            base = self.const_of(node.value)
            if base is None:
                return None
            if base is math and node.attr in _MATH_CONST:
                return _MATH_CONST[node.attr]
            if getattr(base, "__name__", "") == "numpy" and node.attr in _MATH_CONST:
                return _MATH_CONST[node.attr]
            if not hasattr(base, node.attr):
                self.fail(node, f"unknown attribute {node.attr!r}")
            return getattr(base, node.attr)
        return None

    def var(self, name: str) -> str:
        return f"{name}_" if name in _RESERVED or name.startswith("ua_") else name

    def emit(self, line: str, ind: int):
        if not self.dry:
            self.lines.append("    " * ind + line)

    def emit_comments(self, upto: int, ind: int):
        """The source's comments on lines up to ``upto`` not yet written."""
        if self.dry:
            return
        for ln in sorted(k for k in self.comments if k <= upto and k not in self.emitted):
            self.emitted.add(ln)
            if self.comments[ln] and not self.comments[ln].startswith("noqa"):
                text = re.sub(r"\s*noqa:.*$", "", self.comments[ln])
                if text:
                    self.lines += _comment(text, "    " * ind)

    def assign_type(self, name: str, t, node):
        if name in self.params:
            if self.types[name] != t and not (t in SCALARS and self.types[name] in SCALARS
                                              and _join(self.types[name], t, "") ==
                                              self.types[name]):
                self.fail(node, f"argument {name} ({self.types[name]}) assigned a {t}")
            return
        self.types[name] = _join(self.types.get(name), t, self.where(node))

    # --- the two passes -------------------------------------------------------------------
    def generate(self):
        for _ in range(30):
            before = (dict(self.types), self.ret, {k: set(v) for k, v in self.roots.items()},
                      set(self.written))
            self.lines = []
            self.block(self.fdef.body, 1)
            after = (self.types, self.ret, self.roots, self.written)
            if after == before:
                break
        else:
            self.fail(self.fdef, "type inference did not settle")
        self.dry = False
        self.lines = []
        self.block(self.fdef.body, 1)
        body = self.lines
        written = tuple(i for i, p in enumerate(self.params)
                        if self.types[p] == A and p in self.written)
        return self.signature(body), self.ret, written, tuple(dict.fromkeys(self.callees))

    def _const(self, name: str) -> bool:
        """Whether array variable ``name`` is only read (it and every array it views)."""
        return not (self.roots.get(name, set()) & self.written) and name not in self.written

    def signature(self, body: list[str]) -> str:
        ret = self.ret
        args = []
        for p in self.params:
            t = self.types[p]
            if t == A:
                const = "const " if p not in self.written else ""
                args += [f"{const}double *{self.var(p)}", f"int {self.var(p)}_n"]
            else:
                args.append(f"{'double' if t == D else 'int'} {self.var(p)}")
        if isinstance(ret, tuple):
            for j, t in enumerate(ret[1:]):
                args.append(f"{'double' if t == D else 'int'} *out{j}")
        cret = "void" if ret in (None, "none") or isinstance(ret, tuple) else (
            "double" if ret == D else "int")
        head = [f"/* {self.qualname} */"]
        doc = ast.get_docstring(self.fdef)
        if doc:
            head += _comment(doc, "")
        head.append(f"static {cret} {self.name}({', '.join(args) or 'void'}) {{")
        decl, use = self._locals()
        tail = [] if self.ret not in (D, I, B) else [
            "    return " + ("0.0" if self.ret == D else "0") + ";  /* not reached */"]
        if self.ret in (D, I, B) and body and body[-1].strip().startswith("return "):
            tail = []
        return "\n".join(head + decl + use + body + tail + ["}"])

    def _locals(self) -> tuple[list, list]:
        """The locals' declarations (at the top, each initialised) and the (void) uses of
        every name (a parameter or local the C does not read is no warning)."""
        decl = []
        for v, t in sorted(self.types.items()):
            if v in self.params:
                continue
            if t == A:
                const = "const " if self._const(v) else ""
                decl.append(f"    {const}double *{self.var(v)} = 0;")
                decl.append(f"    int {self.var(v)}_n = 0;")
            elif t in SCALARS:
                decl.append(f"    {'double' if t == D else 'int'} {self.var(v)} = "
                            f"{'0.0' if t == D else '0'};")
            else:
                self.fail(self.fdef, f"local {v} holds a {t}")
        uses = []
        for v in self.params + sorted(v for v in self.types if v not in self.params):
            uses.append(f"(void){self.var(v)};")
            if self.types[v] == A:
                uses.append(f"(void){self.var(v)}_n;")
        return decl, ["    " + " ".join(uses[i:i + 8]) for i in range(0, len(uses), 8)]

    # --- statements -----------------------------------------------------------------------
    def block(self, body, ind: int):
        for st in body:
            self.stmt(st, ind)

    def stmt(self, st, ind: int):
        self.emit_comments(st.lineno, ind)
        visit = getattr(self, f"_s_{type(st).__name__.lower()}", None)
        if visit is None:
            self.fail(st, f"statement {type(st).__name__}")
        visit(st, ind)

    def _s_expr(self, st, ind):
        if isinstance(st.value, ast.Constant):  # a docstring
            return
        if not isinstance(st.value, ast.Call):
            self.fail(st, "an expression statement other than a call")
        code, t = self.call(st.value, statement=True)
        if isinstance(t, tuple):
            self.fail(st, "a call's tuple result dropped")
        self.emit(f"{code};", ind)

    def _s_pass(self, st, ind):
        pass

    def _s_break(self, st, ind):
        self.emit("break;", ind)

    def _s_continue(self, st, ind):
        self.emit("continue;", ind)

    def _s_assign(self, st, ind):
        if len(st.targets) != 1:
            for tg in st.targets:
                self._s_assign(ast.Assign(targets=[tg], value=st.value, lineno=st.lineno), ind)
            return
        tg = st.targets[0]
        if isinstance(tg, ast.Tuple):
            return self.unpack(tg, st.value, st, ind)
        code, t = self.expr(st.value)
        if isinstance(t, tuple):
            self.fail(st, "a tuple assigned to one name")
        self.store(tg, code, t, st, ind)

    def unpack(self, tg, value, st, ind):
        names = tg.elts
        if isinstance(value, ast.Call):
            code, t = self.call(value, statement=True, unpack=True)
            if not (isinstance(t, tuple) and len(t) == len(names) + 1):
                self.fail(st, "unpacking a call that returns no tuple of that length")
            tmps = []
            for n, tj in zip(names, t[1:], strict=True):
                if not isinstance(n, ast.Name):
                    self.fail(st, "unpacking into other than names")
                self.assign_type(n.id, tj, st)
                tmps.append(f"&{self.var(n.id)}")
            sep = ", " if not code.endswith("(") else ""
            self.emit(f"{code}{sep}{', '.join(tmps)});", ind)
            return
        if isinstance(value, ast.Tuple) and len(value.elts) == len(names):
            vals = [self.expr(v) for v in value.elts]
            if not self.dry:
                self.emit("{", ind)
            tmp = []
            for j, (code, t) in enumerate(vals):
                if t not in SCALARS:
                    self.fail(st, "unpacking arrays")
                tmp.append(f"ua_t{j}")
                self.emit(f"    {'double' if t == D else 'int'} ua_t{j} = {code};", ind)
            for n, (_, t), tv in zip(names, vals, tmp, strict=True):
                self.store(n, tv, t, st, ind + 1)
            self.emit("}", ind)
            return
        self.fail(st, "tuple assignment of this form")

    def store(self, tg, code, t, st, ind):
        if isinstance(tg, ast.Name):
            self.assign_type(tg.id, t, st)
            if t == A:
                ptr, n = code
                root = self.array_root(st.value if isinstance(st, ast.Assign) else None)
                self.roots[tg.id] = self.roots.get(tg.id, set()) | root
                self.emit(f"{self.var(tg.id)} = {ptr};", ind)
                self.emit(f"{self.var(tg.id)}_n = {n};", ind)
            else:
                self.emit(f"{self.var(tg.id)} = {code};", ind)
            return
        if isinstance(tg, ast.Subscript):
            base = self.subscript_base(tg)
            idx, it = self.expr(tg.slice)
            if it not in (I, B):
                self.fail(st, "an index that is not an integer")
            if t not in SCALARS:
                self.fail(st, "an array stored into an entry")
            self.emit(f"{base}[{idx}] = {code};", ind)
            return
        self.fail(st, f"assignment to {type(tg).__name__}")

    def subscript_base(self, tg) -> str:
        if not isinstance(tg.value, ast.Name) or self.types.get(tg.value.id) != A:
            self.fail(tg, "a store into other than an array variable")
        if isinstance(tg.slice, (ast.Slice, ast.Tuple)):
            self.fail(tg, "a store into a slice or a 2-D index")
        name = tg.value.id
        self.written |= self.roots.get(name, {name}) | {name}
        return self.var(name)

    def array_root(self, node) -> set:
        """The array arguments an array expression views."""
        if node is None:
            return set()
        if isinstance(node, ast.Name):
            return set(self.roots.get(node.id, {node.id}))
        if isinstance(node, ast.Subscript):
            return self.array_root(node.value)
        return set()

    def _s_augassign(self, st, ind):
        op = self.binop_c(st.op, st)
        tg = st.target
        if isinstance(tg, ast.Name):
            cur, ct = self.expr(ast.Name(id=tg.id, ctx=ast.Load(), lineno=st.lineno))
        elif isinstance(tg, ast.Subscript):
            cur, ct = self.expr(ast.Subscript(value=tg.value, slice=tg.slice, ctx=ast.Load(),
                                              lineno=st.lineno))
        else:
            self.fail(st, "augmented assignment to this target")
        val, vt = self.expr(st.value)
        code, t = self.binop(op, cur, ct, val, vt, st)
        self.store(tg, code, t, st, ind)

    def _s_if(self, st, ind):
        c, ct = self.expr(st.test)
        if ct not in SCALARS:
            self.fail(st, "a condition that is not a number")
        self.emit(f"if ({c}) {{", ind)
        self.block(st.body, ind + 1)
        if st.orelse:
            self.emit("} else {", ind)
            self.block(st.orelse, ind + 1)
        self.emit("}", ind)

    def _s_while(self, st, ind):
        if st.orelse:
            self.fail(st, "while ... else")
        c, _ = self.expr(st.test)
        self.emit(f"while ({c}) {{", ind)
        self.block(st.body, ind + 1)
        self.emit("}", ind)

    def _s_for(self, st, ind):
        it = st.iter
        if not (isinstance(st.target, ast.Name) and isinstance(it, ast.Call)
                and isinstance(it.func, ast.Name) and it.func.id == "range"
                and 1 <= len(it.args) <= 3 and not st.orelse and not it.keywords):
            self.fail(st, "a for loop other than over range()")
        args = [self.expr(a) for a in it.args]
        for _, t in args:
            if t not in (I, B):
                self.fail(st, "a range() bound that is not an integer")
        lo, hi, step = ("0", args[0][0], 1) if len(args) == 1 else (args[0][0], args[1][0], 1)
        if len(args) == 3:
            sv = self._int_constant(it.args[2])
            if sv is None or sv == 0:
                self.fail(st, "a range() step that is not a nonzero integer constant")
            step = sv
        v = st.target.id
        self.assign_type(v, I, st)
        cv = self.var(v)
        cmp = "<" if step > 0 else ">"
        inc = f"{cv}++" if step == 1 else (f"{cv}--" if step == -1 else f"{cv} += {step}")
        self.emit(f"for ({cv} = {lo}; {cv} {cmp} {hi}; {inc}) {{", ind)
        self.block(st.body, ind + 1)
        self.emit("}", ind)

    def _int_constant(self, node):
        if isinstance(node, ast.Constant) and type(node.value) is int:
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            v = self._int_constant(node.operand)
            return None if v is None else -v
        v = self.const_of(node)
        return v if type(v) is int else None

    def _s_return(self, st, ind):
        if st.value is None:
            self.ret = _join_ret(self.ret, "none", self.where(st))
            self.emit("return;", ind)
            return
        if isinstance(st.value, ast.Tuple):
            vals = [self.expr(v) for v in st.value.elts]
            for _, t in vals:
                if t not in SCALARS:
                    self.fail(st, "a tuple of other than numbers returned")
            self.ret = _join_ret(self.ret, ("t",) + tuple(D if t == D else I for _, t in vals),
                                 self.where(st))
            if not self.dry:
                for j, (code, _) in enumerate(vals):
                    self.emit(f"*out{j} = {code};", ind)
            self.emit("return;", ind)
            return
        code, t = self.expr(st.value)
        if t not in SCALARS:
            self.fail(st, f"a return of a {t}")
        self.ret = _join_ret(self.ret, t, self.where(st))
        self.emit(f"return {code};", ind)

    # --- expressions ----------------------------------------------------------------------
    def expr(self, node):
        visit = getattr(self, f"_e_{type(node).__name__.lower()}", None)
        if visit is None:
            self.fail(node, f"expression {type(node).__name__}")
        return visit(node)

    def _e_constant(self, node):
        return self._global(node, node.value)

    def _global(self, node, v):
        if isinstance(v, bool):
            return _literal(v), B
        if isinstance(v, int):
            return _literal(v), I
        if isinstance(v, float):
            return _literal(v), D
        type_name = type(v).__name__
        if type_name in ("int64", "int32", "uint64"):
            self.fail(node, "a numpy integer constant")
        if type_name == "float64":
            return _literal(float(v)), D
        self.fail(node, f"a global of type {type_name}")

    def _e_name(self, node):
        if node.id in self.types:
            t = self.types[node.id]
            if t == A:
                return (self.var(node.id), f"{self.var(node.id)}_n"), A
            return self.var(node.id), t
        if node.id in self.assigned:  # not assigned yet in this pass of the inference
            if not self.dry:
                self.fail(node, f"{node.id} read before it is assigned")
            return self.var(node.id), I
        return self._global(node, self.glob(node, node.id))

    def _e_attribute(self, node):
        v = self.const_of(node)
        if v is None:
            self.fail(node, f"attribute {node.attr} of a local (only .shape[0] of an array)")
        base = self.const_of(node.value)
        if type(v) is int and hasattr(base, "_fields"):  # a packed layout's index: named
            label = type(base).__name__.removesuffix("Layout")
            return self.mod.define(f"{label}_{node.attr}", v), I
        return self._global(node, v)

    def _e_subscript(self, node):
        val = node.value
        if isinstance(val, ast.Attribute) and val.attr == "shape":
            if not (isinstance(val.value, ast.Name) and self.types.get(val.value.id) == A):
                self.fail(node, "shape of other than an array variable")
            if self._int_constant(node.slice) != 0:
                self.fail(node, "an array's shape other than shape[0] (arrays are 1-D)")
            return f"{self.var(val.value.id)}_n", I
        (ptr, n), t = self._array(val, node)
        if isinstance(node.slice, ast.Slice):
            if node.slice.step is not None:
                self.fail(node, "a slice with a step")
            lo = self._index(node.slice.lower, node) if node.slice.lower is not None else None
            hi = self._index(node.slice.upper, node) if node.slice.upper is not None else None
            if lo is None:
                return (ptr, hi if hi is not None else n), A
            return (f"({ptr} + {lo})", f"({hi if hi is not None else n} - {lo})"), A
        if isinstance(node.slice, ast.Tuple):
            self.fail(node, "a 2-D index (hooks take 1-D arrays)")
        idx = self._index(node.slice, node)
        return f"{ptr}[{idx}]", D

    def _index(self, node, where):
        code, t = self.expr(node)
        if t not in (I, B):
            self.fail(where, "an index that is not an integer")
        return code

    def _array(self, node, where):
        code, t = self.expr(node)
        if t != A:
            self.fail(where, f"a subscript of a {t}")
        return code, t

    _BIN = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//",
            ast.Mod: "%", ast.Pow: "**"}

    def binop_c(self, op, node):
        if type(op) not in self._BIN:
            self.fail(node, f"operator {type(op).__name__}")
        return self._BIN[type(op)]

    def binop(self, op, a, at, b, bt, node):
        for t in (at, bt):
            if t not in SCALARS:
                self.fail(node, f"arithmetic on a {t}")
        both_int = at in (I, B) and bt in (I, B)
        if op == "/":
            return f"((double)({a}) / (double)({b}))" if both_int else f"({a} / {b})", D
        if op == "**":
            if both_int:
                self.fail(node, "an integer power (write float(...) ** ...)")
            return f"pow({a}, {b})", D
        if op == "//":
            return (f"ua_ifloordiv({a}, {b})", I) if both_int else (f"floor({a} / {b})", D)
        if op == "%":
            return (f"ua_imod({a}, {b})", I) if both_int else (f"ua_fmod({a}, {b})", D)
        return f"({a} {op} {b})", I if both_int else D

    def _e_binop(self, node):
        op = self.binop_c(node.op, node)
        a, at = self.expr(node.left)
        b, bt = self.expr(node.right)
        return self.binop(op, a, at, b, bt, node)

    def _e_unaryop(self, node):
        c, t = self.expr(node.operand)
        if t not in SCALARS:
            self.fail(node, f"a unary operator on a {t}")
        if isinstance(node.op, ast.Not):
            return f"(!{c})", B
        if isinstance(node.op, ast.USub):
            return f"(-{c})", I if t == B else t
        if isinstance(node.op, ast.UAdd):
            return c, t
        self.fail(node, f"operator {type(node.op).__name__}")

    _CMP = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
            ast.NotEq: "!="}

    def _e_compare(self, node):
        parts = []
        left, lt = self.expr(node.left)
        for op, right in zip(node.ops, node.comparators, strict=True):
            if type(op) not in self._CMP:
                self.fail(node, f"comparison {type(op).__name__}")
            r, rt = self.expr(right)
            if lt not in SCALARS or rt not in SCALARS:
                self.fail(node, "a comparison of other than numbers")
            parts.append(f"({left} {self._CMP[type(op)]} {r})")
            left, lt = r, rt
        return (parts[0] if len(parts) == 1 else "(" + " && ".join(parts) + ")"), B

    def _e_boolop(self, node):
        op = " && " if isinstance(node.op, ast.And) else " || "
        vals = [self.expr(v) for v in node.values]
        for _, t in vals:
            if t not in SCALARS:
                self.fail(node, "and/or of other than numbers")
        return "(" + op.join(c for c, _ in vals) + ")", B

    def _e_ifexp(self, node):
        c, _ = self.expr(node.test)
        a, at = self.expr(node.body)
        b, bt = self.expr(node.orelse)
        t = _join(at, bt, self.where(node))
        if t not in SCALARS:
            self.fail(node, "a conditional expression of arrays")
        return f"({c} ? {a} : {b})", t

    def _e_call(self, node):
        return self.call(node)

    def call(self, node, *, statement=False, unpack=False):  # noqa: C901, PLR0911, PLR0912 (one branch per callee)
        f = node.func
        if node.keywords:
            self.fail(node, "keyword arguments")
        args = [self.expr(a) for a in node.args]
        if isinstance(f, ast.Attribute):
            base = self.const_of(f.value)
            if base is math or getattr(base, "__name__", "") == "numpy":
                if f.attr not in _MATH:
                    self.fail(node, f"{getattr(base, '__name__', '')}.{f.attr} (no C99 "
                                    f"<math.h> counterpart)")
                for _, t in args:
                    if t not in SCALARS:
                        self.fail(node, f"{f.attr} of an array")
                cargs = ", ".join(f"(double)({c})" if t != D else c for c, t in args)
                if f.attr == "isfinite":
                    return f"(isfinite({cargs}) != 0)", B
                return f"{_MATH[f.attr]}({cargs})", D
            obj = getattr(base, f.attr, None) if base is not None else None
            if getattr(obj, "py_func", None) is None:
                self.fail(node, f"a call of attribute {f.attr}")
            fname = f.attr
        else:
            if not isinstance(f, ast.Name) or f.id in self.types:
                self.fail(node, "a call of a local")
            fname = f.id
            obj = self.glob(f, f.id)
            if obj is getattr(builtins, f.id, None):
                return self.builtin(f.id, args, node)
        py = getattr(obj, "py_func", None)
        if py is None:
            self.fail(node, f"a call of {fname}, which is not a hook (compiled with "
                            f"underact.parts.hook)")
        if py.__name__ == "_is_finite" and py.__module__ == "underact.parts":
            (c, t), = args
            return f"(isfinite((double)({c})) != 0)", B
        if py.__name__ == "_uniform" and py.__module__ == "underact.parts":
            if len(args) != 1 or args[0][1] not in SCALARS:
                self.fail(node, "uniform() of one number")
            return args[0]
        types = tuple(t for _, t in args)
        name, ret, written = self.mod.function(obj, types)
        if not self.dry:
            self.callees.append(name)
        for i, (_, t) in enumerate(args):
            if t == A and i in written:
                root = self.array_root(node.args[i])
                self.written |= root
                if isinstance(node.args[i], ast.Name):
                    self.written.add(node.args[i].id)
        cargs = []
        for code, t in args:
            cargs += list(code) if t == A else [code]
        if isinstance(ret, tuple):
            if not unpack:
                self.fail(node, f"{fname} returns a tuple: unpack it (a, b = {fname}(...))")
            return f"{name}({', '.join(cargs)}", ret
        if ret in (None, "none"):
            if not statement:
                self.fail(node, f"{fname} returns nothing")
            return f"{name}({', '.join(cargs)})", "none"
        return f"{name}({', '.join(cargs)})", ret

    def builtin(self, name, args, node):
        for _, t in args:
            if t not in SCALARS:
                self.fail(node, f"{name}() of an array")
        if name == "int" and len(args) == 1:
            c, t = args[0]
            return (f"((int)({c}))" if t == D else c), I
        if name == "float" and len(args) == 1:
            return f"((double)({args[0][0]}))", D
        if name == "bool" and len(args) == 1:
            return f"(({args[0][0]}) != 0)", B
        if name == "abs" and len(args) == 1:
            c, t = args[0]
            return (f"fabs({c})", D) if t == D else (f"ua_iabs({c})", I)
        if name in ("min", "max") and len(args) >= 2:
            c, t = args[0]
            for c2, t2 in args[1:]:
                t = _join(t, t2, self.where(node))
                if t == D:
                    c = f"ua_f{name}({c}, {c2})"
                else:
                    c = f"ua_i{name}({c}, {c2})"
            return c, (I if t == B else t)
        self.fail(node, f"builtin {name}() with {len(args)} arguments")


def _join_ret(a, b, where):
    if a is None:
        return b
    if a == b:
        return a
    if isinstance(a, tuple) and isinstance(b, tuple) and len(a) == len(b):
        return ("t",) + tuple(D if D in (x, y) else I for x, y in zip(a[1:], b[1:], strict=True))
    if "none" in (a, b) or isinstance(a, tuple) or isinstance(b, tuple):
        raise Unsupported(f"{where}: returns both {a} and {b}")
    return _join(a, b, where)
