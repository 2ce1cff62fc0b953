"""The rewriting of one hook into its lane version: the kind inference over the whole
function, then the code generation, statement by statement (the package docstring's table
of the supported constructs)."""

from __future__ import annotations

import ast
import inspect
import math
import textwrap
from typing import TYPE_CHECKING

from ...parts import FASTMATH_SOURCE
from ..lanes import MATH_FUNCTIONS
from .kinds import UNIFORM, VARYING, Kind, Unsupported, is_varying, join, varying
from .reductions import split_reductions

if TYPE_CHECKING:  # the module that calls the lowering
    from .module import LaneModule

_BIN = {ast.Add: ("+", "add"), ast.Sub: ("-", "sub"), ast.Mult: ("*", "mul"),
        ast.Div: ("/", "div"), ast.Pow: ("**", "pow"), ast.FloorDiv: ("//", "floordiv"),
        ast.Mod: ("%", "mod")}


_CMP = {ast.Lt: ("<", "lt"), ast.LtE: ("<=", "le"), ast.Gt: (">", "gt"), ast.GtE: (">=", "ge"),
        ast.Eq: ("==", "eq"), ast.NotEq: ("!=", "ne")}


_NUMPY_NAMES = {"arctanh": "atanh", "arcsin": "asin", "arccos": "acos", "arctan": "atan",
                "arctan2": "atan2", "power": "pow", "absolute": "abs"}  # numpy -> math names


_UNARY_MATH = {"sqrt": "sqrt", "fabs": "abs", "floor": "floor", "ceil": "ceil",
               "trunc": "trunc", "isfinite": "isfinite"}


def _is_int_const(node) -> bool:
    return isinstance(node, ast.Constant) and type(node.value) is int


class _Lowering:
    def __init__(self, mod: LaneModule, fdef: ast.FunctionDef, kinds: tuple, g: dict,
                 lname: str, qualname: str, work: tuple = (), inline: bool = False):
        self.mod = mod
        self.inline = inline
        self.fdef = split_reductions(fdef)  # sums over loops as four partial sums
        self.g = g
        self.lname = lname
        self.qualname = qualname
        args = fdef.args
        if args.vararg or args.kwarg or args.kwonlyargs or args.defaults or args.posonlyargs:
            raise Unsupported(f"{qualname}: only plain positional arguments")
        self.params = [a.arg for a in args.args]
        if len(self.params) != len(kinds):
            raise Unsupported(f"{qualname}: {len(kinds)} arguments for {len(self.params)}")
        self.kinds = dict(zip(self.params, kinds, strict=True))
        self.work = {w for w in work if self.kinds.get(w) == Kind.A}  # see LaneModule.function
        if len(self.work) != len(work):
            raise Unsupported(f"{qualname}: work arrays {work} are not all lane arrays")
        self.ret = None
        self.lines: list[str] = []
        self.tmp = 0
        self.needs_uniform: set[str] = set()  # names used in loop bounds and slice bounds
        self.entry_uniform: list[str] = []  # varying arguments the code needs uniform
        self.inferring = False
        self.dry = False  # the inference: each construct's kinds, no code (see _dry)

    # --- helpers ------------------------------------------------------------------------------
    def fresh(self, base="_t"):
        self.tmp += 1
        return f"{base}{self.tmp}"

    def emit(self, line: str, ind: int):
        if not self.dry:
            self.lines.append("    " * ind + line)

    def glob(self, name):
        if name in self.g:
            return self.g[name]
        import builtins

        if hasattr(builtins, name):
            return getattr(builtins, name)
        raise Unsupported(f"{self.qualname}: unknown name {name!r}")

    def const_of(self, node):
        """The value of a global expression (a constant, a layout index), or raise."""
        if isinstance(node, ast.Name) and node.id not in self.kinds:
            return self.glob(node.id)
        if isinstance(node, ast.Attribute):
            base = self.const_of(node.value)
            return getattr(base, node.attr)
        raise Unsupported("not a global")

    # --- kind inference -----------------------------------------------------------------------
    def infer(self):
        """Fixed point of variable kinds over the function (flow-insensitive)."""
        self._find_uniform_needs(self.fdef.body)
        for name in self.params:
            if name in self.needs_uniform and self.kinds[name] in (Kind.I, Kind.V):
                self.entry_uniform.append(name)
                self.kinds[name] = Kind.UI if self.kinds[name] == Kind.I else Kind.U
        self.assigned = {n.id for n in ast.walk(self.fdef) if isinstance(n, ast.Name)
                         and isinstance(n.ctx, ast.Store)}
        self.inferring = True
        for _ in range(20):
            before = dict(self.kinds), self.ret
            self._dry(lambda: self.block(self.fdef.body, 1, "_act", 0))
            if (dict(self.kinds), self.ret) == before:
                break
        else:
            raise Unsupported(f"{self.qualname}: kind inference did not settle")
        self.inferring = False

    def _dry(self, run):
        """``run()`` as the kind inference: the visitor without code (each construct
        returns its kind and no code, emits nothing and uses no temporary name)."""
        dry, n_lines, tmp = self.dry, len(self.lines), self.tmp
        self.dry = True
        try:
            return run()
        finally:
            self.dry = dry
            del self.lines[n_lines:]
            self.tmp = tmp

    def _find_uniform_needs(self, body):
        for node in ast.walk(ast.Module(body=body, type_ignores=[])):
            if isinstance(node, ast.For) and isinstance(node.iter, ast.Call):
                for a in node.iter.args:
                    for n in ast.walk(a):
                        if isinstance(n, ast.Name):
                            self.needs_uniform.add(n.id)
            if isinstance(node, ast.Slice):
                for part in (node.lower, node.upper):
                    for n in ast.walk(part) if part is not None else ():
                        if isinstance(n, ast.Name):
                            self.needs_uniform.add(n.id)

    def assign_kind(self, name, k, depth):
        if name in self.params and self.kinds[name] in (Kind.A, Kind.R):
            if k != self.kinds[name]:
                raise Unsupported(f"{self.qualname}: array argument {name} rebound")
            return
        if name in self.needs_uniform and k in (Kind.I, Kind.V):
            if depth > 0:
                raise Unsupported(f"{self.qualname}: bound {name} assigned under a varying "
                                  f"branch")
            k = Kind.UI if k == Kind.I else Kind.U
        elif depth > 0 and not isinstance(k, tuple) and k in UNIFORM:
            k = varying(k)
        if depth > 0 and k == Kind.A:
            raise Unsupported(f"{self.qualname}: an array view chosen under a varying branch")
        self.kinds[name] = join(self.kinds.get(name), k)

    def _check_range(self, st):
        it = st.iter
        if not (isinstance(st.target, ast.Name) and isinstance(it, ast.Call)
                and isinstance(it.func, ast.Name) and it.func.id == "range" and not st.orelse
                and it.func.id not in self.kinds and 1 <= len(it.args) <= 3):
            raise Unsupported(f"{self.qualname}: a for loop other than over range()")

    def _global_kind(self, v):
        """The kind of a constant (a literal or a global's value)."""
        if isinstance(v, bool):
            return Kind.B
        if isinstance(v, int):
            return Kind.UI
        if isinstance(v, float):
            return Kind.U
        raise Unsupported(f"{self.qualname}: constant of type {type(v).__name__}")

    def _callee(self, node):
        """What a call calls: ("math", name) | ("builtin", name) | ("hook", dispatcher)."""
        f = node.func
        if node.keywords:
            raise Unsupported(f"{self.qualname}: keyword arguments")
        if isinstance(f, ast.Attribute):
            base = self.const_of(f.value)
            if base is math or getattr(base, "__name__", "") == "numpy":
                return ("math", f.attr)
            raise Unsupported(f"{self.qualname}: call of an attribute {f.attr}")
        if isinstance(f, ast.Name) and f.id not in self.kinds:
            obj = self.glob(f.id)
            if f.id in ("abs", "min", "max", "float", "int", "bool") and obj is getattr(
                    __import__("builtins"), f.id):
                return ("builtin", f.id)
            py = getattr(obj, "py_func", None)
            if py is not None:
                if py.__module__ == "underact.parts" and py.__name__ == "_is_finite":
                    return ("math", "isfinite")
                if py.__module__ == "underact.parts" and py.__name__ == "_uniform":
                    return ("uniform", None)
                return ("hook", obj)
        raise Unsupported(f"{self.qualname}: call of {ast.dump(f)}")

    def _call_kind(self, what, obj, ks):  # noqa: PLR0911 (one return per callee's rule)
        """The kind of a call's value from its callee and its arguments' kinds."""
        if what == "uniform":  # underact.parts.uniform: the first lane's value, checked
            if len(ks) != 1 or ks[0] not in (Kind.UI, Kind.U, Kind.I, Kind.V):
                raise Unsupported(f"{self.qualname}: uniform() of one number")
            return {Kind.I: Kind.UI, Kind.V: Kind.U}.get(ks[0], ks[0])
        if what == "math":
            name = _NUMPY_NAMES.get(obj, obj)
            if name == "isfinite":
                return Kind.B if all(k in UNIFORM for k in ks) else Kind.M
            if name not in MATH_FUNCTIONS and name not in _UNARY_MATH and name != "abs":
                raise Unsupported(f"{self.qualname}: math.{obj}")
            return Kind.U if all(k in UNIFORM for k in ks) else Kind.V
        if what == "builtin":
            if obj == "int":
                return Kind.UI if ks[0] in UNIFORM else Kind.I
            if obj == "bool":
                return Kind.B if ks[0] in UNIFORM else Kind.M
            if obj == "float":
                return Kind.U if ks[0] in UNIFORM else Kind.V
            if obj == "abs":
                return ks[0] if ks[0] in (Kind.UI, Kind.I) else (Kind.U if ks[0] in UNIFORM
                                                                else Kind.V)
            k = ks[0]
            for x in ks[1:]:
                k = join(k, x)
            return k
        return self._hook_ret(obj, ks)

    def _hook_ret(self, disp, ks):
        if all(k in UNIFORM for k in ks):
            raise Unsupported(f"{self.qualname}: a hook called with uniform arguments only")
        try:
            _, ret = self.mod.function(disp, tuple(ks))
        except Unsupported:
            ret = _scalar_return_kind(disp)
        if ret is None:
            raise Unsupported(f"{self.qualname}: recursion")
        return ret

    # --- code generation ----------------------------------------------------------------------

    def generate(self):
        self.infer()
        sig = [f"{p}__in" if p in self.entry_uniform else p for p in self.params]
        head = f"def {self.lname}({', '.join(sig + ['_m', '_nu'])}):"
        inline = ", inline='always'" if self.inline else ""
        self.lines = [f"@numba.njit(fastmath={FASTMATH_SOURCE}, _nrt=False{inline})", head,
                      f"    # lane version of {self.qualname} (generated)"]
        for name, k in sorted(self.kinds.items()):
            if name in self.params:
                continue
            if k in (Kind.V, Kind.I):
                self.emit(f"{name} = V_bc(0.0)", 1)
            elif k == Kind.M:
                self.emit(f"{name} = V_mbc(False)", 1)
        for name in self.entry_uniform:  # a varying argument used as a loop or slice bound
            conv = "int(V_uni" if self.kinds[name] == Kind.UI else "(V_uni"
            self.emit(f"{name} = {conv}({name}__in, _m, _nu))", 1)
        self.masked_returns = self._has_inner_return(self.fdef.body)
        rk = self.ret
        if self.masked_returns and rk not in (None, Kind.NONE):
            for i, k in enumerate(_flat(rk)):
                self.emit(f"_ret{i} = {'V_mbc(False)' if k in ('m', 'b') else 'V_bc(0.0)'}", 1)
        self.emit("_act = _m", 1)
        self.block(self.fdef.body, 1, "_act", 0)
        ends_in_return = bool(self.fdef.body) and isinstance(self.fdef.body[-1], ast.Return)
        if rk not in (None, Kind.NONE) and self.masked_returns and not ends_in_return:
            self.emit(f"return {self._ret_tuple()}", 1)  # the lanes that fell off the end
        self.ret = rk if rk is not None else Kind.NONE
        return "\n".join(self.lines), self.ret

    def _ret_tuple(self):
        ks = _flat(self.ret)
        names = [f"_ret{i}" for i in range(len(ks))]
        return names[0] if not isinstance(self.ret, tuple) else "(" + ", ".join(names) + ",)"

    def _has_inner_return(self, body):
        """True if a return is anywhere but as the last top-level statement."""
        for i, st in enumerate(body):
            last = i == len(body) - 1
            for n in ast.walk(st):
                if isinstance(n, ast.Return) and not (last and n is st):
                    return True
        return False

    def block(self, body, ind, cm, depth):
        """Statements under mask variable cm; returns the mask after them."""
        start = len(self.lines)
        for st in body:
            if isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant):
                continue  # a docstring
            cm = self.stmt(st, ind, cm, depth)
        if len(self.lines) == start:
            self.emit("pass", ind)
        return cm

    def refresh(self, cm, ind):
        """The mask cm without the lanes that have returned."""
        if not self.masked_returns or cm == "_act":
            return cm
        name = self.fresh("_mk")
        self.emit(f"{name} = V_mand({cm}, _act)", ind)
        return name

    # --- statements: each construct's kinds (dry) and its code ---------------------------------
    def stmt(self, st, ind, cm, depth):
        """One statement under mask variable cm at varying-branch depth ``depth``; returns
        the mask after it. Dry (the inference), it records the kinds it assigns."""
        visit = _STATEMENTS.get(type(st))
        if visit is None:
            raise Unsupported(f"{self.qualname}: {type(st).__name__} statement")
        return visit(self, st, ind, cm, depth)

    def _s_assign(self, st, ind, cm, depth):
        if len(st.targets) != 1:
            raise Unsupported(f"{self.qualname}: chained assignment")
        t = st.targets[0]
        if self.dry:
            k = self.expr(st.value, ind, cm)[1]
            if isinstance(t, ast.Name):
                self.assign_kind(t.id, k, depth)
            elif isinstance(t, ast.Tuple):
                if not (isinstance(k, tuple) and len(k) == len(t.elts) + 1):
                    raise Unsupported(f"{self.qualname}: tuple unpacking of {k}")
                for e, ek in zip(t.elts, k[1:], strict=True):
                    if not isinstance(e, ast.Name):
                        raise Unsupported(f"{self.qualname}: unpacking into {ast.dump(e)}")
                    self.assign_kind(e.id, ek, depth)
            elif not isinstance(t, ast.Subscript):
                raise Unsupported(f"{self.qualname}: assignment to {type(t).__name__}")
            return cm
        if isinstance(t, ast.Subscript):
            self.store(t, st.value, ind, cm, depth)
            return cm
        code, k = self.expr(st.value, ind, cm)
        if isinstance(t, ast.Name):
            self.assign(t.id, code, k, ind, cm, depth)
        else:  # a tuple
            tmp = self.fresh()
            self.emit(f"{tmp} = {code}", ind)
            for i, e in enumerate(t.elts):
                self.assign(e.id, f"{tmp}[{i}]", k[1 + i], ind, cm, depth)
        return cm

    def _s_augassign(self, st, ind, cm, depth):
        binop = ast.BinOp(left=_load(st.target), op=st.op, right=st.value)
        if self.dry:
            if isinstance(st.target, ast.Name):
                self.assign_kind(st.target.id, self.expr(binop, ind, cm)[1], depth)
            return cm
        if isinstance(st.target, ast.Name):
            code, k = self.expr(binop, ind, cm)
            self.assign(st.target.id, code, k, ind, cm, depth)
        else:
            self.store(st.target, binop, ind, cm, depth)
        return cm

    def _s_expr(self, st, ind, cm, depth):
        code, _ = self.expr(st.value, ind, cm)
        self.emit(code, ind)
        return cm

    def _s_pass(self, st, ind, cm, depth):
        return cm

    def _s_jump(self, st, ind, cm, depth):  # break, continue
        if self.dry and depth > 0:
            raise Unsupported(f"{self.qualname}: break/continue under a varying branch")
        self.emit("break" if isinstance(st, ast.Break) else "continue", ind)
        return cm

    def _s_if(self, st, ind, cm, depth):
        code, k = self.expr(st.test, ind, cm)
        if self.dry:
            d = depth + (1 if is_varying(k) else 0)
            self.block(st.body, ind + 1, cm, d)
            self.block(st.orelse, ind + 1, cm, d)
            return cm
        if not is_varying(k):
            self.emit(f"if {code}:", ind)
            self.block(st.body, ind + 1, cm, depth)
            if st.orelse:
                self.emit("else:", ind)
                self.block(st.orelse, ind + 1, cm, depth)
        else:
            c = self.fresh("_c")
            self.emit(f"{c} = {self.as_mask(code, k)}", ind)
            mt = self.fresh("_mk")
            self.emit(f"{mt} = V_mand({cm}, {c})", ind)
            self.emit(f"if V_any({mt}):", ind)
            self.block(st.body, ind + 1, mt, depth + 1)
            if st.orelse:
                me = self.fresh("_mk")
                self.emit(f"{me} = V_mandnot({cm}, {c})", ind)
                self.emit(f"if V_any({me}):", ind)
                self.block(st.orelse, ind + 1, me, depth + 1)
        if any(isinstance(n, ast.Return) for n in ast.walk(st)):
            cm = self.refresh(cm, ind)
        return cm

    def _s_for(self, st, ind, cm, depth):
        if self.dry:
            self._check_range(st)
            self.kinds[st.target.id] = Kind.UI
            self.block(st.body, ind + 1, cm, depth)
            return cm
        args = [self.uniform(a, ind, cm) for a in st.iter.args]
        self.emit(f"for {st.target.id} in range({', '.join(args)}):", ind)
        has_ret = any(isinstance(n, ast.Return) for n in ast.walk(st))
        inner = cm
        if has_ret and self.masked_returns:
            inner = self.fresh("_mk")
            self.emit(f"{inner} = V_mand({cm}, _act)", ind + 1)
            # every lane has returned, or the block goes to the scalar path: the loop ends
            self.emit(f"if _nu[0] != 0.0 or not V_any({inner}):", ind + 1)
            self.emit("break", ind + 2)
        self.block(st.body, ind + 1, inner, depth)
        if has_ret:
            cm = self.refresh(cm, ind)
        return cm

    def _s_while(self, st, ind, cm, depth):
        code, k = self.expr(st.test, ind, cm)
        if self.dry and is_varying(k):
            raise Unsupported(f"{self.qualname}: while on a varying condition")
        self.emit(f"while {code}:", ind)
        self.block(st.body, ind + 1, cm, depth)
        return cm

    def _s_return(self, st, ind, cm, depth):
        if self.dry:
            k = Kind.NONE if st.value is None else self.expr(st.value, ind, cm)[1]
            if depth > 0:
                k = varying(k)
            if k == Kind.A:
                raise Unsupported(f"{self.qualname}: returns an array")
            self.ret = join(self.ret, k)
            return cm
        self.ret_stmt(st, ind, cm, depth)
        return cm

    def ret_stmt(self, st, ind, cm, depth):
        rk = self.ret
        if rk in (None, Kind.NONE):
            if depth == 0:
                self.emit("return", ind)
            elif self.masked_returns:
                self.emit(f"_act = V_mandnot(_act, {cm})", ind)
            return
        code, k = self.expr(st.value, ind, cm)
        if not self.masked_returns:
            self.emit(f"return {self.coerce(code, k, rk, ind)}", ind)
            return
        vals = [code] if not isinstance(rk, tuple) else None
        if vals is None:
            tmp = self.fresh()
            self.emit(f"{tmp} = {code}", ind)
            vals = [f"{tmp}[{i}]" for i in range(len(rk) - 1)]
        ks = _flat(k)
        for i, (v, vk, rki) in enumerate(zip(vals, ks, _flat(rk), strict=True)):
            v = self.coerce(v, vk, rki, ind)
            sel = "V_mselect" if rki == Kind.M else "V_select"
            if rki in VARYING:
                self.emit(f"_ret{i} = {sel}({cm}, {v}, _ret{i})", ind)
            else:
                self.emit(f"_ret{i} = {v}", ind)
        if depth == 0:
            self.emit(f"return {self._ret_tuple()}", ind)
        else:
            self.emit(f"_act = V_mandnot(_act, {cm})", ind)

    def coerce(self, code, have, want, ind, cm="_act"):  # noqa: PLR0911 (one return per conversion)
        """code of kind ``have`` as a value of kind ``want``."""
        if have == want or want == Kind.A:
            return code
        if want in UNIFORM:
            if have in (Kind.I, Kind.V):  # a bound: the first lane's value, checked
                return f"{'int' if want == 'ui' else 'float'}(V_uni({code}, {cm}, _nu))"
            return code
        if want in (Kind.V, Kind.I):
            if have == Kind.M:
                return f"V_tofloat({code})"
            return code if have in (Kind.V, Kind.I) else f"V_bc({code})"
        if want == Kind.M:
            if have in (Kind.V, Kind.I):
                return f"V_tomask({code})"
            return code if have == Kind.M else f"V_mbc({code})"
        if isinstance(want, tuple):
            tmp = self.fresh()
            self.emit(f"{tmp} = {code}", ind)
            parts = [self.coerce(f"{tmp}[{i}]", h, w, ind)
                     for i, (h, w) in enumerate(zip(have[1:], want[1:], strict=True))]
            return "(" + ", ".join(parts) + ",)"
        raise Unsupported(f"{self.qualname}: {have} as {want}")

    def assign(self, name, code, k, ind, cm, depth):
        want = self.kinds[name]
        code = self.coerce(code, k, want, ind, cm)
        if depth > 0 and want in VARYING:
            sel = "V_mselect" if want == Kind.M else "V_select"
            self.emit(f"{name} = {sel}({cm}, {code}, {name})", ind)
        else:
            self.emit(f"{name} = {code}", ind)

    def store(self, target, value, ind, cm, depth=0):
        arr, ak = self.expr(target.value, ind, cm)
        whole = depth == 0 and isinstance(target.value, ast.Name) and \
            target.value.id in self.work  # a work array outside any varying branch
        if ak == Kind.R:
            idx = self.row_index(target.slice, ind, cm)
            val, vk = self.expr(value, ind, cm)
            val = self.coerce(val, vk, Kind.V, ind)
            fn = "V_rstore" if len(idx) == 1 else "V_rstore2"
            self.emit(f"{fn}({arr}, {', '.join(idx)}, {val}, {cm})", ind)
            return
        if ak != Kind.A or isinstance(target.slice, ast.Slice):
            raise Unsupported(f"{self.qualname}: store into {ak}")
        idx, ik = self.expr(target.slice, ind, cm)
        val, vk = self.expr(value, ind, cm)
        if vk not in UNIFORM | {Kind.I, Kind.V}:
            val = self.coerce(val, vk, Kind.V, ind)
        if ik in UNIFORM:  # a work array's row in every lane (an index that varies: masked)
            self.emit(f"V_mstore({arr}, {idx}, {val}, {'True' if whole else cm})", ind)
        else:
            self.emit(f"V_mstorei({arr}, {idx}, {val}, {cm})", ind)

    def row_index(self, node, ind, cm):
        """The code of each index into a per-run row (one or two; uniform or varying
        integers)."""
        if isinstance(node, ast.Slice):
            raise Unsupported(f"{self.qualname}: a slice of a per-run row")
        elts = node.elts if isinstance(node, ast.Tuple) else [node]
        if len(elts) > 2:
            raise Unsupported(f"{self.qualname}: {len(elts)} indices into a per-run row")
        out = []
        for e in elts:
            code, k = self.expr(e, ind, cm)
            if k not in (Kind.UI, Kind.I):
                raise Unsupported(f"{self.qualname}: an index of kind {k} into a per-run row")
            out.append(code)
        return out

    def row_load(self, base, node, ind, cm):
        """The code of a load from a per-run row (None in the inference)."""
        idx = self.row_index(node, ind, cm)
        if self.dry:
            return None
        fn = "V_rload" if len(idx) == 1 else "V_rload2"
        return f"{fn}({base}, {', '.join(idx)}, {cm})"

    def as_mask(self, code, k):
        if k == Kind.M:
            return code
        if k in (Kind.V, Kind.I):
            return f"V_tomask({code})"
        return f"V_mbc({code})"

    def uniform(self, node, ind, cm):
        """Code of a value the code needs uniform (a loop bound, a slice bound)."""
        code, k = self.expr(node, ind, cm)
        if k in UNIFORM:
            return code
        if k in (Kind.I, Kind.V):
            return f"int(V_uni({code}, {cm}, _nu))"
        raise Unsupported(f"{self.qualname}: bound of kind {k}")

    # --- expressions: each construct's (code, kind); dry, (None, kind) --------------------------
    def expr(self, node, ind, cm):
        """(code, kind) of an expression; may emit statements before it. Dry (the
        inference), (None, kind) and nothing emitted."""
        visit = _EXPRESSIONS.get(type(node))
        if visit is None:
            raise Unsupported(f"{self.qualname}: expression {type(node).__name__}")
        return visit(self, node, ind, cm)

    def _e_constant(self, node, ind, cm):
        k = Kind.NONE if node.value is None else self._global_kind(node.value)
        return (None if self.dry else repr(node.value)), k

    def _e_name(self, node, ind, cm):
        if node.id in self.kinds:
            return node.id, self.kinds[node.id]
        if self.inferring and node.id in self.assigned:
            return node.id, Kind.UI  # not assigned yet in this pass
        v = self.glob(node.id)
        k = self._global_kind(v)
        return (None if self.dry else _literal(v)), k

    def _e_attribute(self, node, ind, cm):
        if isinstance(node.value, ast.Name) and node.value.id in self.kinds:
            if self.kinds[node.value.id] == Kind.A and node.attr == "shape":
                return f"{node.value.id}.shape", Kind.SHAPE
            raise Unsupported(f"{self.qualname}: attribute {node.attr} of a local")
        v = self.const_of(node)
        k = self._global_kind(v)
        return (None if self.dry else _literal(v)), k

    def _e_subscript(self, node, ind, cm):
        base, vk = self.expr(node.value, ind, cm)
        if vk == Kind.R:  # a gather of each lane's entry of its own row
            return self.row_load(base, node.slice, ind, cm), Kind.V
        if isinstance(node.slice, ast.Slice):
            if vk != Kind.A or node.slice.step is not None:
                raise Unsupported(f"{self.qualname}: slice of {vk}")
            if self.dry:
                return None, Kind.A
            lo = "" if node.slice.lower is None else self.uniform(node.slice.lower, ind, cm)
            hi = "" if node.slice.upper is None else self.uniform(node.slice.upper, ind, cm)
            return f"{base}[{lo}:{hi}]", Kind.A
        idx, ik = self.expr(node.slice, ind, cm)
        if vk == Kind.A:
            if ik not in UNIFORM | VARYING:
                raise Unsupported(f"{self.qualname}: index of kind {ik}")
            load = f"V_load({base}, {idx})" if ik in UNIFORM else f"V_loadi({base}, {idx}, {cm})"
            return load, Kind.V
        if vk in (Kind.SHAPE, Kind.UA):
            if ik not in UNIFORM:
                raise Unsupported(f"{self.qualname}: varying index into {vk}")
            return f"{base}[{idx}]", Kind.UI
        if isinstance(vk, tuple) and _is_int_const(node.slice):
            return f"{base}[{idx}]", vk[1 + node.slice.value]
        raise Unsupported(f"{self.qualname}: subscript of {vk}")

    def _e_binop(self, node, ind, cm):
        op = type(node.op)
        if op not in _BIN:
            raise Unsupported(f"{self.qualname}: operator {op.__name__}")
        (a, ak), (b, bk) = self.expr(node.left, ind, cm), self.expr(node.right, ind, cm)
        for x in (ak, bk):
            if x not in UNIFORM | {Kind.I, Kind.V}:
                raise Unsupported(f"{self.qualname}: arithmetic on {x}")
        if ak in UNIFORM and bk in UNIFORM:
            k = Kind.UI if ak == bk == Kind.UI and op not in (ast.Div, ast.Pow) else Kind.U
        else:
            ints = {ak, bk} <= {Kind.UI, Kind.I} and op in (ast.Add, ast.Sub, ast.Mult,
                                                           ast.FloorDiv, ast.Mod)
            k = Kind.I if ints else Kind.V
        sym, name = _BIN[op]
        if ak in UNIFORM and bk in UNIFORM:
            return f"({a} {sym} {b})", k
        if name == "pow" and isinstance(node.right, ast.Constant) and \
                node.right.value in (2, 2.0):
            return f"V_mul({a}, {a})", k
        return f"V_{name}({a}, {b})", k

    def _e_unaryop(self, node, ind, cm):
        a, ak = self.expr(node.operand, ind, cm)
        if isinstance(node.op, ast.Not):
            if ak in UNIFORM:
                return f"(not {a})", Kind.B
            return (None if self.dry else f"V_mnot({self.as_mask(a, ak)})"), Kind.M
        if isinstance(node.op, (ast.USub, ast.UAdd)):
            if ak not in UNIFORM | {Kind.I, Kind.V}:
                raise Unsupported(f"{self.qualname}: unary minus of {ak}")
            if isinstance(node.op, ast.UAdd):
                return a, ak
            return (f"(-{a})", ak) if ak in UNIFORM else (f"V_neg({a})", ak)
        raise Unsupported(f"{self.qualname}: unary {type(node.op).__name__}")

    def _e_compare(self, node, ind, cm):
        codes = [self.expr(node.left, ind, cm)] + [self.expr(c, ind, cm)
                                                   for c in node.comparators]
        for op in node.ops:
            if type(op) not in _CMP:
                raise Unsupported(f"{self.qualname}: comparison {type(op).__name__}")
        for _, x in codes:
            if x not in UNIFORM | {Kind.I, Kind.V}:
                raise Unsupported(f"{self.qualname}: comparison of {x}")
        k = Kind.B if all(x in UNIFORM for _, x in codes) else Kind.M
        if self.dry:
            return None, k
        parts = []
        for i, op in enumerate(node.ops):
            (a, ak), (b, bk) = codes[i], codes[i + 1]
            sym, name = _CMP[type(op)]
            parts.append(f"({a} {sym} {b})" if ak in UNIFORM and bk in UNIFORM
                         else f"V_{name}({a}, {b})")
        if k == Kind.B:
            return "(" + " and ".join(parts) + ")", k
        out = parts[0]
        for p in parts[1:]:
            out = f"V_mand({out}, {p})"
        return out, k

    def _e_boolop(self, node, ind, cm):
        vals = [self.expr(v, ind, cm) for v in node.values]
        k = Kind.B if all(x in UNIFORM for _, x in vals) else Kind.M
        if self.dry:
            return None, k
        if k == Kind.B:
            sep = " and " if isinstance(node.op, ast.And) else " or "
            return "(" + sep.join(c for c, _ in vals) + ")", k
        fn = "V_mand" if isinstance(node.op, ast.And) else "V_mor"
        out = self.as_mask(*vals[0])
        for c, ck in vals[1:]:
            out = f"{fn}({out}, {self.as_mask(c, ck)})"
        return out, k

    def _e_ifexp(self, node, ind, cm):
        c, ck = self.expr(node.test, ind, cm)
        a, ak = self.expr(node.body, ind, cm)
        b, bk = self.expr(node.orelse, ind, cm)
        k = join(ak, bk)
        k = varying(k) if is_varying(ck) else k
        if self.dry:
            return None, k
        if ck in UNIFORM:
            if is_varying(k):
                a, b = self.coerce(a, ak, k, ind), self.coerce(b, bk, k, ind)
            return f"({a} if {c} else {b})", k
        sel = "V_mselect" if k == Kind.M else "V_select"
        return f"{sel}({self.as_mask(c, ck)}, {a}, {b})", k

    def _e_tuple(self, node, ind, cm):
        vals = [self.expr(e, ind, cm) for e in node.elts]
        k = (Kind.TUPLE,) + tuple(x for _, x in vals)
        return (None if self.dry else "(" + ", ".join(c for c, _ in vals) + ",)"), k

    def _e_call(self, node, ind, cm):
        what, obj = self._callee(node)
        args = [self.expr(a, ind, cm) for a in node.args]
        k = self._call_kind(what, obj, [x for _, x in args])
        if self.dry:
            return None, k
        return self.call(what, obj, args, k, ind, cm)

    def call(self, what, obj, args, k, ind, cm):  # noqa: C901, PLR0911 (one return per callee's rule)
        """The code of a call of kind k with its arguments' (code, kind)."""
        if what == "uniform":
            return self.coerce(args[0][0], args[0][1], k, ind, cm), k
        if what == "math":
            name = _NUMPY_NAMES.get(obj, obj)
            if k in UNIFORM:
                if name == "abs":
                    return f"abs({args[0][0]})", k
                return f"math.{name}({', '.join(c for c, _ in args)})", k
            vname = _UNARY_MATH.get(name, name)
            return f"V_{vname}({', '.join(c for c, _ in args)})", k
        if what == "builtin":
            if k in UNIFORM:
                return f"{obj}({', '.join(c for c, _ in args)})", k
            if obj == "int":
                return f"V_trunc({args[0][0]})", k
            if obj == "float":
                return args[0][0], k
            if obj == "bool":
                return self.as_mask(*args[0]), k
            if obj == "abs":
                return f"V_abs({args[0][0]})", k
            fn = "V_min" if obj == "min" else "V_max"
            out = args[0][0]
            for c, _ in args[1:]:
                out = f"{fn}({out}, {c})"
            return out, k
        ks = tuple(ak for _, ak in args)
        try:
            lname, _ = self.mod.function(obj, ks)
        except Unsupported as exc:
            why = f"{obj.py_func.__module__}.{obj.py_func.__qualname__}: {exc}"
            if why not in self.mod.fallbacks:
                self.mod.fallbacks.append(why)
            return self.per_lane(obj, args, k, ind, cm)
        return f"{lname}({', '.join(c for c, _ in args)}, {cm}, _nu)", k

    def per_lane(self, disp, args, k, ind, cm):
        """The scalar hook called on each active lane's column (what was not vectorized)."""
        g = self.mod.inject(disp, disp.py_func.__name__.lstrip("_") or "f")
        lane = self.fresh("_l")
        ks = _flat(k) if k not in (Kind.NONE, None) else []
        res = [self.fresh("_r") for _ in ks]
        for r, rk in zip(res, ks, strict=True):
            self.emit(f"{r} = {'V_mbc(False)' if rk == 'm' else 'V_bc(0.0)'}", ind)
        vals = []
        for code, ak in args:
            if ak in UNIFORM:
                vals.append(code)
            elif ak in _LANE_ARG:  # the lane's own value (its column, its row)
                vals.append(_LANE_ARG[ak].format(c=code, lane=lane))
            else:
                raise Unsupported(f"{self.qualname}: per-lane argument of kind {ak}")
        self.emit(f"for {lane} in range(W):", ind)
        self.emit(f"if V_mlane({cm}, {lane}):", ind + 1)
        call = f"{g}({', '.join(vals)})"
        if not ks:
            self.emit(call, ind + 2)
            return "None", Kind.NONE
        s = self.fresh("_s")
        self.emit(f"{s} = {call}", ind + 2)
        for i, (r, rk) in enumerate(zip(res, ks, strict=True)):
            v = s if not isinstance(k, tuple) else f"{s}[{i}]"
            if rk == Kind.M:
                self.emit(f"{r} = V_minsert({r}, {lane}, bool({v}))", ind + 2)
            else:
                self.emit(f"{r} = V_insert({r}, {lane}, {v})", ind + 2)
        if isinstance(k, tuple):
            return "(" + ", ".join(res) + ",)", k
        return res[0], k


# a varying argument of a scalar hook called lane by lane: the lane's value
_LANE_ARG = {Kind.A: "{c}[:, {lane}]", Kind.R: "{c}[{lane}]", Kind.I: "int(V_lane({c}, {lane}))",
             Kind.V: "V_lane({c}, {lane})", Kind.M: "V_mlane({c}, {lane})"}


# the visitor's dispatch: one entry per construct of the package docstring's table
_STATEMENTS = {ast.Assign: _Lowering._s_assign, ast.AugAssign: _Lowering._s_augassign,
               ast.Expr: _Lowering._s_expr, ast.Pass: _Lowering._s_pass,
               ast.Break: _Lowering._s_jump, ast.Continue: _Lowering._s_jump,
               ast.If: _Lowering._s_if, ast.For: _Lowering._s_for,
               ast.While: _Lowering._s_while, ast.Return: _Lowering._s_return}
_EXPRESSIONS = {ast.Constant: _Lowering._e_constant, ast.Name: _Lowering._e_name,
                ast.Attribute: _Lowering._e_attribute, ast.Subscript: _Lowering._e_subscript,
                ast.BinOp: _Lowering._e_binop, ast.UnaryOp: _Lowering._e_unaryop,
                ast.Compare: _Lowering._e_compare, ast.BoolOp: _Lowering._e_boolop,
                ast.IfExp: _Lowering._e_ifexp, ast.Tuple: _Lowering._e_tuple,
                ast.Call: _Lowering._e_call}


def _flat(k):
    return list(k[1:]) if isinstance(k, tuple) else [k]


def _load(target):
    t = ast.parse(ast.unparse(target), mode="eval").body
    return t


def _literal(v):
    if isinstance(v, (bool, int)):
        return repr(v)
    if isinstance(v, float):
        if math.isfinite(v):
            return repr(v)
        return f"float({str(v)!r})"
    raise Unsupported(f"global value {v!r}")


def _scalar_return_kind(disp):
    """The kind of what a scalar hook returns (for the lane-by-lane call): from its
    return statements."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(disp.py_func)))
    except (OSError, TypeError):
        return Kind.V
    kinds = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Return) and n.value is not None:
            v = n.value
            if isinstance(v, ast.Tuple):
                kinds.add((Kind.TUPLE,) + tuple(_guess(e) for e in v.elts))
            else:
                kinds.add(_guess(v))
    if not kinds:
        return Kind.NONE
    out = None
    for k in kinds:
        out = join(out, k)
    return out


def _guess(node):
    if isinstance(node, (ast.Compare, ast.BoolOp)) or (
            isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not)) or (
            isinstance(node, ast.Constant) and isinstance(node.value, bool)):
        return Kind.M
    return Kind.V
