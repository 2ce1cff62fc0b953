r"""
How the hardware preset's gains were chosen
===========================================

How the `hardware` preset's gains were chosen: a sweep of finite-time pole sets under the
realistic loop, over sampled plants.

The realistic loop (`underact.analysis.hardware.realistic_loop`): the rigid plant with
damping, encoders of the rig's resolution sampled at 500 Hz, velocities by Quanser's filters
(A = 50 and 100 1/s, Tustin), the output held at 500 Hz, the DC motor and its +-10 V
amplifier. Each candidate is the finite-time design with linear-analog poles -p0 r^k
(k = 3, 2, 1, 0), the estimator of a on (50 1/s), and the entry's other settings; it runs
from `near-upright` on `--plants` plants with m, l, J, L, I each within +-20 % (seed 0).
A run counts when it is *balanced*: no divergence, and \|q_u\| < 0.05 rad over the last
second. Where the plant has a `swing-up` scenario, the nominal plant also starts hanging at
rest with the energy swing-up and catch in charge (the `swing-up` scenario), and so does
each sampled plant (reported, not ranked: the swing-up law is tuned on the nominal plant).
The best candidate balances the most plants near upright and balances the nominal plant
after the swing-up; ties go to the smaller median pendulum residual near upright.

Beside the rig's columns, each candidate runs the same sampled plants in the ideal loop
(the paper's model, exact state, unlimited torque) from `near-upright` and from the
plant's 60 degree start (`paper-1` or `large-angle`), counted *settled* (every position
within 1e-3 of zero for the last second): the ideal loop's criterion. These are reported,
not ranked. A candidate that serves both loops would balance every plant on the rig and
settle most from 60 degrees in the ideal loop; the table shows whether the family has one. ::

    python examples/hardware_sweep.py [--plant qube-servo-2] [--plants 40] [--tau T]
"""

from __future__ import annotations

import argparse
import itertools
import os

import numpy as np

import underact as ua
from underact.analysis.hardware import realistic_loop
from underact.controllers.design import gains_from_poles
from underact.controllers.finite_time import FiniteTimeController
from underact.controllers.presets import HARDWARE_TAU, preset_design
from underact.elements.swing_up import scenario_elements
from underact.registry import draw_factors, plant_for

# UNDERACT_EXAMPLE_QUICK=1 (the documentation's gallery): 6 plants by default and 4 of the
# 15 candidates, a few minutes less; without it, the sweep as it chose the gains
QUICK = os.environ.get("UNDERACT_EXAMPLE_QUICK") == "1"
P0S, RS = ((1.5, 3.0), (2.5, 3.0)) if QUICK else ((1.0, 1.5, 2.0, 3.0, 4.5), (2.0, 2.5, 3.0))


def _last(run) -> np.ndarray:
    """The samples of a run's last second."""
    return run.t >= run.t[-1] - 1.0


def _balanced(run) -> bool:
    """Not diverged, and |q_u| < 0.05 rad over the last second."""
    return (not run.metrics["diverged"]) and bool(np.abs(run.x[_last(run), 2]).max() < 0.05)


def main() -> None:
    # the first line of the text under the title (sphinx-gallery runs the file without it)
    text = (__doc__ or "").split("\n\n")
    ap = argparse.ArgumentParser(description=text[1].splitlines()[0] if len(text) > 1 else None)
    ap.add_argument("--plant", default="qube-servo-2")
    ap.add_argument("--plants", type=int, default=6 if QUICK else 40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tau", type=float, default=HARDWARE_TAU,
                    help="degree of homogeneity of every candidate (default: hardware's)")
    args = ap.parse_args()
    entry = ua.plant_entry(args.plant)
    nom = entry.params()
    loop = realistic_loop(args.plant)
    fields = tuple(plant_for(nom).uncertain_fields)
    f = draw_factors(fields, range(args.plants), level=0.2, seed=args.seed,
                     n_total=args.plants)
    plants = [loop.true_plant.perturbed(**dict(zip(fields, r.tolist(), strict=True)))
              for r in f]
    x0 = np.tile(np.asarray(entry.scenario("near-upright").x0, float), (args.plants, 1))
    # the ideal loop: the controller's own model of the same draws, exact state
    ideal = [nom.perturbed(**dict(zip(fields, r.tolist(), strict=True))) for r in f]
    wide = next(entry.scenario(s) for s in ("paper-1", "large-angle") if s in entry.scenarios)
    # the swing-up start, where the plant has one: hanging at rest, the swing-up in charge
    swing = next((s for s in entry.scenarios.values() if s.swing_up), None)
    if swing is not None:
        x0_swing = np.tile(np.asarray(swing.x0, float), (args.plants, 1))
        swing_elements = scenario_elements(swing, entry, nom)
    base = preset_design("tuned", entry)
    best = None
    if QUICK:
        print(f"quick mode (UNDERACT_EXAMPLE_QUICK=1): {len(P0S) * len(RS)} of the 15 "
              f"candidates, {args.plants} plants; run without it for the full sweep")
    print(f"{args.plant}: {args.plants} plants within +-20 %, realistic loop at 500 Hz"
          + (f", near-upright and {swing.name}" if swing is not None else ", near-upright"))
    print(f"tau = {args.tau:g}; ideal loop: settled of {args.plants} from near-upright and "
          f"{wide.name}")
    print("   p0     r   balanced  swing-up: nominal, of N   median |q_u| last 1 s  median |q_a|"
          "   ideal: near-upright  60 deg")
    for p0, r in itertools.product(P0S, RS):
        poles = tuple(-p0 * r**k for k in (3, 2, 1, 0))
        d = base.with_(beta=tuple(gains_from_poles(poles)), a_estimator=50.0,
                       name="hardware", tau=args.tau)
        c = FiniteTimeController(d, nom, warn=False)
        t = ua.simulate(plants, c, x0, sensor=loop.sensor, elements=loop.elements,
                        t_final=10.0, save_every=20)
        good = [run for run in (t.run(i) for i in range(args.plants)) if _balanced(run)]
        ok = len(good)
        ok_swing, nominal_swing = 0, True
        if swing is not None:
            ts = ua.simulate([loop.true_plant] + plants, c,
                             np.vstack([x0_swing[:1], x0_swing]), sensor=loop.sensor,
                             elements=swing_elements + loop.elements, t_final=swing.t_final,
                             save_every=20)
            nominal_swing = _balanced(ts.run(0))
            ok_swing = sum(_balanced(ts.run(i + 1)) for i in range(args.plants))
        tails = [run.x[_last(run)] for run in good]
        ru = [np.abs(x[:, 2]).max() for x in tails]
        ra = [np.abs(x[:, 0]).max() for x in tails]
        med_u = float(np.median(ru)) if ru else float("nan")
        med_a = float(np.median(ra)) if ra else float("nan")
        swing_col = (f"{'yes' if nominal_swing else 'no':>3s}  {ok_swing:5d}/{args.plants}"
                     if swing is not None else "   -        -")
        settled = []
        for sc in (entry.scenario("near-upright"), wide):
            ti = ua.simulate(ideal, c, np.tile(np.asarray(sc.x0, float), (args.plants, 1)),
                             t_final=sc.t_final, save_every=100)
            settled.append(int(ti.to_pandas()["settled"].sum()))
        print(f"{p0:5.1f} {r:5.1f} {ok:5d}/{args.plants}  {swing_col:>14s}  {med_u:12.4f} "
              f"{med_a:20.4f}   {settled[0]:12d}/{args.plants}  {settled[1]:3d}/{args.plants}")
        key = (ok, nominal_swing, -med_u if ru else -1.0)
        if best is None or key > best[0]:
            best = (key, p0, r)
    _, p0, r = best
    print(f"best: p0 = {p0}, r = {r}: poles {tuple(-p0 * r**k for k in (3, 2, 1, 0))}")


if __name__ == "__main__":
    main()
