"""The vectorizer: a part's scalar hook, rewritten to run W runs at once in SIMD lanes.

A part is written once, as scalar numba code for one run (:mod:`underact.parts`). For the
lane path the kernel factory hands each hook to :func:`LaneModule.function`, which reads the
hook's Python source and writes a *lane version* of it (SPMD on SIMD, as ISPC does):

* every value is **uniform** (the same in every run of the block: loop counters, offsets,
  ``t``, literals) or **varying** (one per run: a ``LaneVec`` or ``LaneMask`` of
  :mod:`underact.simulation.lanes`); a kind inference over the whole function decides which;
* arrays become lane arrays, ``(entries, W)``, and ``x[i]`` one vector load of row i;
* a branch on a varying condition runs both sides under masks (skipping a side no lane
  takes), assignments inside become selects and stores become masked stores; a ``return``
  inside one saves its value for those lanes and retires them;
* a loop bound must be uniform: a varying one (``range(int(p[k]))``) takes the value of the
  first lane and flags the block when another lane differs (the block then runs again on the
  scalar path, so the result is always right);
* math calls become libmvec vector calls; calls to other hooks become calls to their lane
  versions, specialised on which arguments are varying.

What the vectorizer cannot rewrite (integer bit operations, ``while`` on a varying
condition, ...) is not an error: that call runs lane by lane, calling the scalar hook on
each run's column, inside the vector code. :attr:`LaneModule.fallbacks` lists them.
The kinds are the :class:`Kind` enumeration.

Supported constructs (anything else raises :class:`Unsupported`, and that hook's calls run
lane by lane):

=====================================  ==============================================
construct                              in the lane version
=====================================  ==============================================
``x = e``, ``a, b = f(...)``,          a variable's kind is the join of every value it
``x += e``                             is assigned (a tuple unpacks a tuple kind)
``arr[i] = e``                         a store into a lane array (masked in a branch)
``r[i] = e``, ``r[i, j]``              a per-run row (kind R, e.g. a run's samples): each
                                       lane reads and writes its own row, at an index of
                                       its own
``if c:`` ... ``else:``                uniform c: a branch; varying c: both sides under
                                       masks, a side no lane takes skipped
``return e``                           anywhere; under a varying branch it saves e for
                                       those lanes and retires them (a loop in which
                                       every lane has returned ends)
``for k in range(a, b, s)``            uniform bounds; a varying bound takes the first
                                       lane's value and flags the block
``while c:``                           uniform c only
``break``, ``continue``                outside varying branches
``+ - * / ** // %``, unary ``-``       on uniform and varying numbers
``< <= > >= == !=``, ``and or not``    uniform bools or varying masks
``a if c else b``                      a select where c varies
``x[i]``, ``x[i:j]``, ``x.shape``      a row of a lane array, a view, its shape;
                                       ``LAY[k]`` with a uniform k
``math.f``, ``np.f``                   libmvec vector calls, ``isfinite``
``abs min max int float bool``         by the kinds of their arguments
a call of another hook                 its lane version, specialised on which
                                       arguments vary
``uniform(x)``                         (:func:`underact.parts.uniform`) the first live
                                       lane's value, the block flagged when another
                                       lane differs: a count or offset read from the
                                       parameters, so that what it bounds or offsets
                                       stays uniform
``for i in range(..): acc += e``       four partial sums and a remainder loop
                                       (:mod:`.reductions`): four short chains of
                                       additions instead of one long one
=====================================  ==============================================
"""

from .kinds import Kind, Unsupported
from .module import LaneModule

__all__ = ["LaneModule", "Unsupported", "Kind"]
