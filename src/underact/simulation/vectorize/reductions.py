"""Sums over a loop split into four partial sums, in the lane version of a hook.

A loop whose body is one ``acc += e`` (or ``acc -= e``) is one chain of additions: each
waits for the one before, about 4 to 5 cycles on current x86 cores. On the scalar path
LLVM breaks such a chain itself (the hooks' fast-math flags allow it to reassociate: it
vectorizes the loop with several partial sums). In the lane version every term is already
a vector of W runs, LLVM's loop vectorizer leaves the loop alone, and the chain stays:
the 82 terms of a sum over the RBF weights cost about 400 cycles of latency where the
loads and multiplies need under 100.

:func:`split_reductions` rewrites such loops in the syntax tree, before the kind
inference, into the same sum over four partial sums::

    for i in range(lo, hi):          _r1 = 0.0; _r2 = 0.0; _r3 = 0.0
        acc += e(i)          ->      for i in range(lo, q, 4):        # q = lo + 4 k <= hi
                                         acc += e(i); _r1 += e(i + 1)
                                         _r2 += e(i + 2); _r3 += e(i + 3)
                                     for i in range(q, hi):
                                         acc += e(i)
                                     acc += (_r1 + _r2) + _r3

(``acc -= e(i)`` the same, each partial sum subtracting its terms, then added.)

The terms are the same; only the order of the additions changes (as the scalar path's
LLVM changes it), which moves a sum by a few units in its last place. A loop of fewer than
four terms runs as written and then adds three zeros. Only a plain sum is rewritten: a loop
with a step, an ``else``, any other statement in its body, a term that reads the sum
itself or calls anything but a math function, stays as written.
"""

from __future__ import annotations

import ast
import copy
import itertools

__all__ = ["split_reductions", "PARTS"]

PARTS = 4  # partial sums per split loop

_PURE_BUILTINS = {"abs", "min", "max", "float"}


def _pure(node, acc: str) -> bool:
    """Whether ``node`` is a term that can be evaluated for i + 1, i + 2, ... in any order:
    it does not read the sum and calls only math functions."""
    for n in ast.walk(node):
        if isinstance(n, ast.Name) and n.id == acc:
            return False
        if isinstance(n, ast.NamedExpr | ast.Lambda | ast.Yield | ast.Await):
            return False
        if isinstance(n, ast.Call):
            f = n.func
            if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) \
                    and f.value.id in ("math", "np", "numpy"):
                continue
            if isinstance(f, ast.Name) and f.id in _PURE_BUILTINS:
                continue
            return False
    return True


def _shifted(node, loop_var: str, k: int):
    """A copy of ``node`` with the loop variable i read as i + k."""

    class Shift(ast.NodeTransformer):
        def visit_Name(self, n):
            if n.id == loop_var and isinstance(n.ctx, ast.Load):
                return ast.BinOp(left=ast.Name(id=loop_var, ctx=ast.Load()), op=ast.Add(),
                                 right=ast.Constant(value=k))
            return n

    return Shift().visit(copy.deepcopy(node))


def _match(st):
    """(loop variable, range arguments, sum's name, operator, term) of a plain sum loop."""
    if not (isinstance(st, ast.For) and not st.orelse and len(st.body) == 1
            and isinstance(st.target, ast.Name) and isinstance(st.iter, ast.Call)
            and isinstance(st.iter.func, ast.Name) and st.iter.func.id == "range"
            and not st.iter.keywords and 1 <= len(st.iter.args) <= 2):
        return None
    body = st.body[0]
    if not (isinstance(body, ast.AugAssign) and isinstance(body.target, ast.Name)
            and isinstance(body.op, ast.Add | ast.Sub)):
        return None
    i, acc = st.target.id, body.target.id
    if acc == i or not _pure(body.value, acc):
        return None
    return i, st.iter.args, acc, body.op, body.value


def _rewrite(st, names) -> list:
    i, args, acc, op, term = _match(st)
    lo, hi = (ast.Constant(value=0), args[0]) if len(args) == 1 else args
    tag = next(names)
    parts = [f"_r{tag}_{k}" for k in range(1, PARTS)]

    def name(n, store=False):
        return ast.Name(id=n, ctx=ast.Store() if store else ast.Load())

    def assign(n, value):
        return ast.Assign(targets=[name(n, True)], value=value)

    def aug(n, value, o=op):
        return ast.AugAssign(target=name(n, True), op=copy.deepcopy(o), value=value)

    def rng(*a):
        return ast.Call(func=ast.Name(id="range", ctx=ast.Load()), args=list(a), keywords=[])

    out = [assign(p, ast.Constant(value=0.0)) for p in parts]
    # q = lo + max(hi - lo, 0) // PARTS * PARTS (an empty range stays empty: hi < lo would
    # otherwise put q below lo); lo and hi are written out where they are used (pure uniform
    # ints), not bound to names: a loop bound assigned under a varying branch is not allowed
    span = ast.Call(func=ast.Name(id="max", ctx=ast.Load()),
                    args=[ast.BinOp(left=copy.deepcopy(hi), op=ast.Sub(),
                                    right=copy.deepcopy(lo)), ast.Constant(value=0)],
                    keywords=[])
    whole = ast.BinOp(left=ast.BinOp(left=span, op=ast.FloorDiv(),
                                     right=ast.Constant(value=PARTS)),
                      op=ast.Mult(), right=ast.Constant(value=PARTS))
    q = ast.BinOp(left=copy.deepcopy(lo), op=ast.Add(), right=whole)
    main = [aug(acc, copy.deepcopy(term))]
    main += [aug(p, _shifted(term, i, k)) for k, p in enumerate(parts, start=1)]
    out.append(ast.For(target=name(i, True),
                       iter=rng(copy.deepcopy(lo), copy.deepcopy(q), ast.Constant(value=PARTS)),
                       body=main, orelse=[]))
    out.append(ast.For(target=name(i, True), iter=rng(q, copy.deepcopy(hi)),
                       body=[aug(acc, copy.deepcopy(term))], orelse=[]))
    total = name(parts[0])
    for p in parts[1:]:
        total = ast.BinOp(left=total, op=ast.Add(), right=name(p))
    out.append(aug(acc, total, ast.Add()))  # each partial sum already carries the sign
    return out


def split_reductions(fdef: ast.FunctionDef) -> ast.FunctionDef:
    """``fdef`` (changed in place, and returned) with every plain sum loop split into
    :data:`PARTS` partial sums (the module docstring)."""
    names = itertools.count(1)

    def block(body: list) -> list:
        out = []
        for st in body:
            for field in ("body", "orelse"):
                if isinstance(st, ast.For | ast.While | ast.If) and getattr(st, field, None):
                    setattr(st, field, block(getattr(st, field)))
            if _match(st) is not None:
                out += _rewrite(st, names)
            else:
                out.append(st)
        return out

    fdef.body = block(fdef.body)
    ast.fix_missing_locations(fdef)
    return fdef
