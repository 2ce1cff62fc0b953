"""The studies: ``compare``, ``analyze``, ``montecarlo`` and ``rerun``, ``robustness``,
``roa`` and ``tune``."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from .._version import __version__
from ..errors import UnderactError
from ..registry import plant_entry
from ._common import (
    _a_factor_arg,
    _add_loop_options,
    _check_controllers,
    _hint_short_horizon,
    _lanes_arg,
    _loop_from_args,
    _number_arg,
    _positive_float,
    _positive_int,
    _progress,
    _range_arg,
    _seed_arg,
    _study_controllers,
    _uncertainty_args,
    command,
    dt_option,
    no_progress_option,
    plant_option,
    quiet_option,
    t_final_option,
)
from ._tables import _align, _fmt


def _options_compare(sp) -> None:
    sp.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                    help="scenarios (default: each plant's reproduce scenarios)")
    plant_option(sp, default=None, help="one plant (default: every registered plant)")
    dt_option(sp)
    t_final_option(sp, help="simulated time in seconds (default: the scenario's, 10 s)")
    sp.add_argument("--u-max", type=_positive_float("--u-max"), default=None,
                    help="actuator saturation for every controller (N·m)")
    sp.add_argument("--controller", action="append", metavar="FILE",
                    help="also compare this .toml design (repeatable)")
    sp.add_argument("--out", default="compare", help="output directory (default: %(default)s)")
    no_progress_option(sp)
    _add_loop_options(sp, spread=False)


@command("compare", _options_compare,
         help="every controller on every scenario, both plants: table, compare.csv/json, overlay "
              "and decay plots")
def cmd_compare(args) -> int:
    from ..analysis.compare import (
        check_loop,
        compare_controllers,
        default_plants,
        rig_plants,
        run_compare,
        write_compare,
    )

    scenarios = args.scenarios or None
    loop = _loop_from_args(args, plant_entry(args.plant) if args.plant else None, spread=False)
    rig = check_loop(loop, args.u_max)
    plants = [args.plant] if args.plant else list(rig_plants() if rig else default_plants())
    for p in plants:
        for s in scenarios or ():
            plant_entry(p).scenario(s)  # fail before creating anything
    extra = list(args.controller or [])
    names = {p: list(dict.fromkeys(compare_controllers(p, loop.name) + extra)) for p in plants}
    for p in plants:
        _check_controllers(names[p], p, u_max=args.u_max)
    Path(args.out).mkdir(parents=True, exist_ok=True)  # fail before the runs, not after
    t0 = time.perf_counter()
    runs: list = []
    try:
        for p in plants:
            run_compare(scenarios, [p], names[p], u_max=args.u_max, dt=args.dt,
                        t_final=args.t_final, progress=_progress(args), into=runs, loop=loop)
    except KeyboardInterrupt:
        if runs:
            write_compare(Path(args.out), runs)
        print(f"underact: interrupted; {len(runs)} complete runs written to {args.out}",
              file=sys.stderr)
        return 130
    write_compare(Path(args.out), runs)
    if rig:
        print(loop.describe() + " (the nominal unit)")
    print(format_compare([r.record() for r in runs]))
    print(f"\nwrote {args.out}/compare.csv, compare.json, overlay_*.png, decay.png "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0


def format_compare(records: list[dict]) -> str:
    rig = any("balanced" in r for r in records)  # the rig's success, where a run has it
    cols = [("plant", "plant", None), ("scenario", "scenario", None),
            ("controller", "controller", None),
            ("balanced", "balanced", None) if rig else ("settled", "settled", None),
            ("settling_time_s", "t_s (s)", ".4g"), ("peak_abs_u", "peak |u|", ".3g"),
            ("control_energy", "∫u²", ".3g"), ("ise", "ISE (q_a, q_u)", ".3g"),
            ("residual", "residual |q_a|, |q_u|", ".2g"),
            ("saturated_fraction", "sat", ".2g"), ("lemma1_bound_s", "Lemma 1 T", ".3g")]
    rows = []
    for r in records:
        pos = r["positions"]
        r = {**r, "ise": _pair(r, "ise", pos, ".3g"), "residual": _pair(r, "residual", pos, ".2g")}
        row = [r[k] if k in ("ise", "residual") else (_fmt(r[k], f) if f else _fmt(r[k]))
               for k, _, f in cols]
        if r["diverged"]:
            row.append(f"diverged at {r['divergence_time_s']:.3g} s: {r['divergence_reason']}")
        else:
            row.append("")
        rows.append(row)
    return _align([h for _, h, _ in cols] + ["divergence"], rows)


def _pair(r: dict, key: str, positions: list, spec: str) -> str:
    vals = [r.get(f"{key}_{p}") for p in positions]
    if all(v is None for v in vals):
        return "-"
    return ", ".join(_fmt(v, spec) for v in vals)


def _options_analyze(sp) -> None:
    sp.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                    help="scenarios to start from (default: near-upright); the first is the "
                         "one the divergence prediction is checked on")
    plant_option(sp)
    sp.add_argument("--controller", action="append", metavar="NAME",
                    help="controller name or .toml design, repeatable (default: tuned, "
                         "backstepping, sliding-mode, lqr; with --loop rig the rig's design "
                         "and lqr)")
    _uncertainty_args(sp, plants=300, when="")
    sp.add_argument("--seed", type=_seed_arg(), default=1, help="seed of the draws (default: "
                    "%(default)s)")
    dt_option(sp)
    t_final_option(sp, help="horizon in s (default: the longest scenario's)")
    sp.add_argument("--out", default="results/analyze", help="output folder "
                    "(default: %(default)s)")
    no_progress_option(sp)
    _add_loop_options(sp, spread=True)


@command("analyze", _options_analyze,
         help="a design's robustness explained: the linearised true closed loop (input leak "
              "included) over sampled plants and the box's vertices, beside the measured Monte "
              "Carlo outcome on the same draws")
def cmd_analyze(args) -> int:
    import csv

    from ..analysis.robust_study import plot_study, robust_study

    entry = plant_entry(args.plant)
    scenarios = args.scenarios or ["near-upright"]
    for sc in scenarios:
        entry.scenario(sc)  # fail before creating anything
    loop = _loop_from_args(args, entry)
    controllers = (_study_controllers(args, entry, loop) if loop.name == "rig" else
                   args.controller or ["tuned", "backstepping", "sliding-mode", "lqr"])
    _check_controllers(controllers, args.plant, warn=False)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = (lambda m: print(m, file=sys.stderr)) if _progress(args) else None
    t0 = time.perf_counter()
    study = robust_study(args.plant, controllers, scenarios, spread=args.uncertainty,
                         n_plants=args.plants, seed=args.seed, t_final=args.t_final,
                         dt=args.dt, progress=log, loop=loop)
    doc = {"version": __version__, "command": "analyze", **study.to_dict()}
    from ..jsonsafe import dumps

    (out / "analysis.json").write_text(dumps(doc, indent=2))
    rows = study.rows()
    with open(out / "draws.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot_study(study, out / "abscissa_vs_a.png")
    print(study.describe())
    print(f"\nwrote {out}/analysis.json, draws.csv, abscissa_vs_a.png "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0


def _options_montecarlo(sp) -> None:
    sp.add_argument("scenario", metavar="SCENARIO", help="the scenario to start from")
    plant_option(sp)
    sp.add_argument("--controller", action="append", metavar="NAME",
                    help="controller name or .toml design, repeatable (default: the loop's "
                         "default design, 'underact list', and lqr)")
    _add_loop_options(sp, spread=True)
    sp.add_argument("--runs", type=_positive_int("--runs"), default=1000,
                    help="sampled plants per level (default: %(default)s)")
    sp.add_argument("--uncertainty", nargs="+", default=[0.2],
                    type=_number_arg("--uncertainty", float, lambda v: 0 <= v < 1,
                                     "in [0, 1)"),
                    help="relative spread of every uncertain parameter; several values "
                         "give success against uncertainty (default: 0.2)")
    sp.add_argument("--distribution", default="uniform", choices=("uniform", "normal"),
                    help="factor 1 + u U(-1, 1) or 1 + u N(0, 1) (default: %(default)s)")
    sp.add_argument("--seed", type=_seed_arg(), default=0, help="seed of the draws")
    sp.add_argument("--chunk", type=_positive_int("--chunk"), default=250,
                    help="runs per stored chunk (default: %(default)s)")
    dt_option(sp)
    t_final_option(sp)
    sp.add_argument("--x0-spread", nargs="+", metavar="HALF_WIDTH", default=None,
                    type=_number_arg("--x0-spread", float, lambda v: math.isfinite(v) and v >= 0,
                                     "finite and >= 0"),
                    help="random initial states: a uniform offset in +-HALF_WIDTH (state "
                         "units) on the scenario's x0, one value for every state or one per "
                         "state")
    sp.add_argument("--disturbance", type=_range_arg("--disturbance"), default=None,
                    metavar="LOW:HIGH",
                    help="random disturbance: amplitude of F_d = A sin(omega t) uniform in "
                         "[LOW, HIGH] times the plant's disturbance scale (m g l), replacing "
                         "the scenario's")
    sp.add_argument("--no-early-exit", action="store_true",
                    help="run every run to the horizon (default: stop once settled, on the "
                         "rig once the pendulum has stayed within 0.01 rad for 2 s, balanced; "
                         "a diverged run always stops)")
    sp.add_argument("--lanes", type=_lanes_arg, default=None,
                    help="the engine path of every chunk: 4 or 8 runs per SIMD vector, or 1 "
                         "(scalar); default: this machine's choice when the study starts, "
                         "kept in the manifest for a resume (4 runs on AVX2 and AVX-512 "
                         "alike, 1 anywhere)")
    sp.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run the chunks on this Dask distributed scheduler (e.g. "
                         "tcp://10.0.0.1:8786) instead of here; this process writes them")
    sp.add_argument("--out", default="results/montecarlo", help="output folder; the same "
                    "command on the same folder resumes (default: %(default)s)")
    quiet_option(sp)


@command("montecarlo", _options_montecarlo,
         help="Monte Carlo over sampled plants: success with its Wilson interval, quantiles, paired"
              " comparison; a resumable Parquet store")
def cmd_montecarlo(args) -> int:
    import itertools

    from ..analysis.montecarlo import (
        MonteCarloSpec,
        paired_comparison,
        plot_study,
        read_runs,
        run_montecarlo,
        summarize,
    )
    from ..jsonsafe import dumps

    entry = plant_entry(args.plant)
    loop = _loop_from_args(args, entry)
    spec = MonteCarloSpec(plant=args.plant, scenario=args.scenario,
                          controllers=tuple(_study_controllers(args, entry, loop)),
                          runs=args.runs, levels=tuple(args.uncertainty), seed=args.seed,
                          distribution=args.distribution, t_final=args.t_final, dt=args.dt,
                          chunk=args.chunk, x0_spread=tuple(args.x0_spread or ()),
                          disturbance_range=args.disturbance,
                          early_exit=not args.no_early_exit, lanes=args.lanes,
                          loop=loop.to_dict())
    _check_controllers(spec.controllers, args.plant)
    from ..progress import RunProgress

    bar = RunProgress("montecarlo", quiet=args.quiet)
    t0 = time.perf_counter()
    run_montecarlo(spec, args.out, progress=bar, scheduler=args.scheduler)
    wall = time.perf_counter() - t0
    df = read_runs(args.out)
    summary = summarize(df, order=spec.controllers)
    pairs = [paired_comparison(df, a, b, lv) for lv in spec.levels
             for a, b in itertools.combinations(spec.controllers, 2)]
    out = Path(args.out)
    recorded = json.loads((out / "manifest.json").read_text())["spec"]  # its engine path too
    (out / "summary.json").write_text(dumps({"version": __version__, "spec": recorded,
                                             "summary": summary, "paired": pairs,
                                             "wall_s": wall}, indent=2))
    plot_study(df, summary, out / "montecarlo.png",
               input_unit=plant_entry(args.plant).plant_class.input_unit)
    crit = loop.success
    rig = loop.name == "rig"  # "neither" on a rig: the track limit or off upright at the end
    rows = [[f"±{100 * s['level']:g} %", s["controller"],
             f"{s['succeeded']}/{s['runs']} ({100 * s['wilson_low']:.1f}-"
             f"{100 * s['wilson_high']:.1f} %)", str(s["diverged"]), str(s["neither"]),
             (_fmt(s["residual_q_u"]["median"], ".2g") if rig
              else _fmt(s["settling_time_s"]["median"])),
             *([_fmt(100 * s["saturated_fraction_median"], ".3g")] if rig else []),
             _fmt(s["peak_abs_u"]["median"], ".3g"), _fmt(s["peak_abs_u"]["p95"], ".3g")]
            for s in summary]
    print(f"{loop.describe()}")
    if rig and spec.early_exit:
        from ..observers.rig import EXIT_HOLD

        print(f"early exit: a run whose |q_u| stays below {loop.exit_band:g} rad for "
              f"{EXIT_HOLD:g} s "
              f"stops there, balanced; its residual and clipped time are measured up to "
              f"the exit (--no-early-exit: to the horizon)")
    print(_align(["uncertainty", "controller", f"{crit} (95 % CI)", "diverged",
                  "neither",
                  "median residual |q_u|" if rig else "median t_s (s)",
                  *(["median clipped (%)"] if rig else []), "peak |u| median", "p95"], rows))
    for p in pairs:
        verdict = "significant" if p["significant"] else "not significant"
        print(f"±{100 * p['level']:g} %: {p['a']} vs {p['b']}: {p['a_only']} runs only "
              f"{p['a']} {crit}, {p['b_only']} only {p['b']}; McNemar p = "
              f"{p['p_value']:.3g} ({verdict} at 5 %)")
    from ..simulation.lanes import path_name

    print(f"engine path of every chunk: {path_name(recorded['lanes'])} ({recorded['lanes']} "
          f"run{'s' if recorded['lanes'] > 1 else ''} per vector; recorded in manifest.json)")
    print(f"wrote {out}/runs/ (Parquet), summary.json, montecarlo.png ({wall:.1f} s)")
    return 0


def _options_rerun(sp) -> None:
    sp.add_argument("dir", metavar="DIR", help="the study's folder (--out of montecarlo)")
    sp.add_argument("run_id", type=_number_arg("RUN_ID", int, lambda v: v >= 0, ">= 0"),
                    metavar="RUN_ID")
    sp.add_argument("--controller", default=None, help="which controller's row")
    sp.add_argument("--level", type=float, default=None, help="which uncertainty level")


@command("rerun", _options_rerun,
         help="run one row of a Monte Carlo study again from its own stored configuration and "
              "compare its metrics")
def cmd_rerun(args) -> int:
    from ..analysis.montecarlo import rerun_row

    stored, again, paths = rerun_row(args.dir, args.run_id, controller=args.controller,
                                     level=args.level)
    if paths["stored"] == paths["rerun"] or paths["stored"] is None:
        rows = [[k, _fmt(stored[k], ".17g"), _fmt(again[k], ".17g"),
                 "yes" if stored[k] == again[k] else "NO"] for k in stored]
        print(_align(["metric", "stored", "re-run", "equal"], rows))
        same = all(stored[k] == again[k] for k in stored)
        print("re-run equals the stored row bit for bit" if same else
              "re-run differs from the stored row (see docs/numerics.md: the process that "
              "compiled a kernel differs from later ones in the last bits)")
        return 0
    from ..simulation.lanes import path_name
    from ..simulation.paths import compare_across_paths

    print(f"this machine cannot run the row's engine path ({path_name(paths['stored'])}, "
          f"{paths['stored']} runs per vector); re-run on the {path_name(paths['rerun'])} path "
          f"and compared within the cross-path tolerances (docs/numerics.md), not bit for bit")
    verdict = compare_across_paths(stored, again, paths["dt"])
    rows = [[k, _fmt(stored[k], ".17g"), _fmt(again[k], ".17g"),
             ("yes" if verdict[k][0] else "NO") + f" ({verdict[k][1]})"] for k in stored]
    print(_align(["metric", "stored", "re-run", "within tolerance"], rows))
    ok = all(v[0] for v in verdict.values())
    print("re-run agrees with the stored row within the cross-path tolerances" if ok else
          "re-run differs from the stored row beyond the cross-path tolerances")
    return 0


def _options_robustness(sp) -> None:
    plant_option(sp)
    sp.add_argument("--controller", action="append", metavar="NAME",
                    help="controller name or .toml design, repeatable (default: the loop's "
                         "default design and lqr)")
    sp.add_argument("--scenario", default="near-upright",
                    help="the initial state of every criterion but initial-angle (default: "
                         "%(default)s; the suite runs on the nominal plant)")
    sp.add_argument("--criteria", nargs="+", default=None, metavar="NAME",
                    help="criterion groups (default: all: parameters, initial-angle, pulses, "
                         "noise, delay, actuator, velocity-noise, torque-noise, "
                         "torque-response, damping)")
    sp.add_argument("--levels", type=_number_arg("--levels", int, lambda v: v >= 2, ">= 2"),
                    default=21, help="levels per criterion (default: %(default)s)")
    sp.add_argument("--repetitions", type=_positive_int("--repetitions"), default=5,
                    help="random draws per level of a random criterion (default: %(default)s)")
    sp.add_argument("--pulse-max", type=_number_arg("--pulse-max", float,
                                                    lambda v: math.isfinite(v) and v >= 0,
                                                    "finite and >= 0"), default=3.0,
                    help="largest pulse peak, in m g l (default: %(default)g)")
    sp.add_argument("--seed", type=_seed_arg(), default=0)
    dt_option(sp)
    t_final_option(sp, default=15.0, help="horizon of every run, s (default: %(default)g)")
    sp.add_argument("--out", default="results/robustness",
                    help="output folder (default: %(default)s)")
    sp.add_argument("--swing-up", action=argparse.BooleanOptionalAction, default=None,
                    help="run every controller under the plant's swing-up and catch, which "
                         "takes the pendulum up again after a fall (default: on the rig where "
                         "the plant has a swing-up, off in the ideal loop)")
    quiet_option(sp)
    _add_loop_options(sp, spread=False)


@command("robustness", _options_robustness,
         help="the robustness suite: each parameter and each damping alone, the initial angle, "
              "pulses on the pendulum, noise, delay and the actuator, at 21 levels; a score per "
              "criterion")
def cmd_robustness(args) -> int:
    from ..analysis.montecarlo import arrow_columns, write_parquet_atomic
    from ..analysis.robustness_suite import plot_suite, run_suite
    from ..jsonsafe import dumps
    from ..progress import RunProgress

    entry = plant_entry(args.plant)
    entry.scenario(args.scenario)
    loop = _loop_from_args(args, entry, spread=False)
    controllers = _study_controllers(args, entry, loop)
    _check_controllers(controllers, args.plant)
    bar = RunProgress("robustness", quiet=args.quiet)
    t0 = time.perf_counter()
    res = run_suite(args.plant, controllers, scenario=args.scenario, criteria=args.criteria,
                    n_levels=args.levels, repetitions=args.repetitions,
                    pulse_max=args.pulse_max, seed=args.seed, t_final=args.t_final,
                    dt=args.dt, progress=bar, loop=loop, swing_up=args.swing_up)
    wall = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scores = res.scores()
    write_parquet_atomic(arrow_columns(res.runs.copy()), out / "runs.parquet")
    import pandas as pd

    pd.DataFrame(scores).to_csv(out / "scores.csv", index=False)
    res.level_table().to_csv(out / "levels.csv", index=False)
    (out / "robustness.json").write_text(dumps({**res.config, "scores": scores,
                                                "criteria_detail": [
                                                    {"name": c.name,
                                                     "description": c.description,
                                                     "level": c.level_label,
                                                     "levels": list(c.levels),
                                                     "repetitions": c.repetitions}
                                                    for c in res.criteria],
                                                "wall_s": wall}, indent=2))
    plot_suite(res, out / "robustness.png", out / "robustness_levels.png")
    crit = [c.name for c in res.criteria] + ["overall"]
    by = {(r["criterion"], r["controller"]): r for r in scores}
    rows = [[c, by[(c, controllers[0])]["success"], str(by[(c, controllers[0])]["runs"]),
             *(f"{100 * by[(c, n)]['score']:.1f} %" for n in controllers)] for c in crit]
    print(loop.describe() + ("; every controller under the swing-up and catch"
                             if res.config["swing_up"] else "; the balancing law alone"))
    print(_align(["criterion", "success", "runs", *controllers], rows))
    print(f"success: {res.config['success']}")
    print(f"wrote {out}/scores.csv, levels.csv, runs.parquet, robustness.json, robustness.png, "
          f"robustness_levels.png ({wall:.1f} s)")
    return 0


def _options_roa(sp) -> None:
    sp.add_argument("scenario", metavar="SCENARIO", help="the scenario (plant, disturbance, "
                    "the other initial coordinates)")
    plant_option(sp)
    sp.add_argument("--controller", action="append", metavar="NAME",
                    help="controller name or .toml design, repeatable (default: tuned, lqr)")
    sp.add_argument("--grid", nargs="+", metavar="NAME:LO:HI:N",
                    help="two axes, e.g. phi:-1.4:1.4:29 phi_dot:-10:10:29 (the default)")
    dt_option(sp)
    t_final_option(sp)
    sp.add_argument("--plants", type=_positive_int("--plants"), default=None,
                    help="repeat the grid on this many sampled plants (how the region shrinks "
                         "with uncertainty)")
    sp.add_argument("--uncertainty", type=_number_arg("--uncertainty", float,
                                                      lambda v: 0 <= v < 1, "in [0, 1)"),
                    default=0.2, help="spread of the sampled plants (default: %(default)g)")
    sp.add_argument("--seed", type=_seed_arg(), default=0, help="seed of the sampled plants")
    sp.add_argument("--out", default="results/roa", help="output folder (default: %(default)s)")
    quiet_option(sp)
    _add_loop_options(sp, spread=True)


@command("roa", _options_roa,
         help="region of attraction: a grid over two initial coordinates, a heat map per controller")
def cmd_roa(args) -> int:
    from ..analysis.roa import parse_axis, plot_roa, roa_map
    from ..jsonsafe import dumps
    from ..registry import plant_for

    entry = plant_entry(args.plant)
    entry.scenario(args.scenario)
    default = ["phi:-1.4:1.4:29", "phi_dot:-10:10:29"] if args.plant != "cart-pole" else \
        ["theta:-1.4:1.4:29", "theta_dot:-10:10:29"]
    grid = args.grid or default
    if len(grid) != 2:
        raise UnderactError(f"--grid: give two axes NAME:LO:HI:N, got {len(grid)}")
    xa, ya = (parse_axis(g) for g in grid)
    loop = _loop_from_args(args, entry)
    controllers = _study_controllers(args, entry, loop)
    _check_controllers(controllers, args.plant)
    from ..progress import RunProgress

    bar = RunProgress("roa", quiet=args.quiet)
    bar.start(len(controllers) * xa.n * ya.n * (1 + (args.plants or 0)))
    t0 = time.perf_counter()
    maps = roa_map(args.plant, controllers, args.scenario, xa, ya, t_final=args.t_final,
                   dt=args.dt, progress=bar, loop=loop)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = plant_for(entry.params())
    units = dict(zip(model.state_names, model.state_units, strict=True))
    boundary = model.state_names[model.normal_form().unactuated]
    crit = loop.success
    where = "rig loop, nominal unit" if loop.name == "rig" else "ideal loop"
    plot_roa(maps, out / "roa.png", title=f"{args.scenario} on {args.plant} ({where}): {crit} "
             f"region over {xa.name}(0) x {ya.name}(0)", units=units, boundary=boundary)
    (out / "roa.json").write_text(dumps({"version": __version__, "plant": args.plant,
                                         "scenario": args.scenario, "loop": loop.to_dict(),
                                         "maps": [m.to_dict() for m in maps]}, indent=2))
    for m in maps:
        print(f"{m.controller}: {100 * m.settled_fraction:.1f} % of {m.settled.size} starts "
              f"{crit}, {int(m.diverged.sum())} diverged ({where})")
    written = "roa.png, roa.json"
    if args.plants:
        import numpy as np

        from ..analysis.roa import plot_roa_spread, roa_over_plants

        spreads = roa_over_plants(args.plant, controllers, args.scenario, xa, ya,
                                  n_plants=args.plants, uncertainty=args.uncertainty,
                                  seed=args.seed, t_final=args.t_final, dt=args.dt,
                                  progress=bar, loop=loop)
        plot_roa_spread(spreads, out / "roa_plants.png",
                        title=f"{args.scenario} on {args.plant}, {args.plants} plants within "
                              f"±{100 * args.uncertainty:g} % "
                              f"({'rig loop with its spread' if loop.name == 'rig' else where})",
                        units=units,
                        boundary=boundary)
        (out / "roa_plants.json").write_text(dumps({"version": __version__,
                                                    "plant": args.plant,
                                                    "scenario": args.scenario,
                                                    "loop": loop.to_dict(),
                                                    "maps": [m.to_dict() for m in spreads]},
                                                   indent=2))
        for m in spreads:
            pp = m.per_plant
            print(f"{m.controller}: on {pp.size} plants within ±{100 * args.uncertainty:g} %: "
                  f"{100 * m.robust_fraction:.1f} % of the grid {crit} on every plant; per "
                  f"plant {100 * pp.min():.1f} % (min) {100 * np.median(pp):.1f} % (median) "
                  f"{100 * pp.max():.1f} % (max)")
        written += ", roa_plants.png, roa_plants.json"
    bar.finish()
    print(f"wrote {out}/{written} ({time.perf_counter() - t0:.1f} s)")
    return 0


def _options_tune(sp) -> None:
    sp.add_argument("scenarios", nargs="+", metavar="SCENARIO",
                    help="one or more scenarios of the plant")
    sp.add_argument("--u-max", type=_positive_float("--u-max"), default=None,
                    help="limit on peak |u| (N·m)")
    sp.add_argument("--saturate", action="store_true",
                    help="simulate with the actuator clipped at --u-max (instead of penalising "
                         "peak |u| above it)")
    plant_option(sp)
    sp.add_argument("--budget", type=_positive_int("--budget"), default=40,
                    help="number of designs evaluated (default: %(default)s)")
    sp.add_argument("--seed", type=_seed_arg(), default=0, help="seed of the initial simplex")
    dt_option(sp)
    t_final_option(sp)
    sp.add_argument("--out", default="tuned-design.toml", help="design file to write "
                    "(default: %(default)s)")
    sp.add_argument("--robust", action="store_true",
                    help="score each design over sampled plants (the same draws for all): "
                         "first the Wilson lower bound of the success rate, then the median "
                         "settling time")
    _uncertainty_args(sp, plants=100, when=" with --robust")
    sp.add_argument("--a-factor", type=_a_factor_arg, default=None,
                    help="the normal form's a as a multiple of the nominal one: a number, or "
                         "'search' (searched from the worst case over the set; the default "
                         "with --robust); without --robust the preset's value by default")
    sp.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    sp.add_argument("--a-estimator", type=_number_arg("--a-estimator", float,
                                                       lambda v: v >= 0, ">= 0"),
                    default=None, metavar="BANDWIDTH",
                    help="bandwidth (1/s) of the design's estimator of a, 0 = off (default: "
                         "the preset's)")
    _add_loop_options(sp, spread=True)


@command("tune", _options_tune,
         help="search lambda, spread and Gamma to minimise settling time subject to peak |u| <= U; "
              "write a design file")
def cmd_tune(args) -> int:
    from ..analysis.tune import RobustSet, tune
    from ..controllers.files import save_design

    entry = plant_entry(args.plant)
    for sc in args.scenarios:
        entry.scenario(sc)  # fail before the search
    out = Path(args.out)
    if out.suffix != ".toml":
        raise UnderactError(f"--out: a design file must end in .toml, got {args.out!r}")
    if not out.parent.exists():
        raise UnderactError(f"--out: directory {str(out.parent)!r} does not exist")
    if out.exists() and not args.force:
        raise UnderactError(f"--out: {args.out} exists; give --force to overwrite it")
    robust = (RobustSet(spread=args.uncertainty, n_plants=args.plants, seed=args.seed)
              if args.robust else None)
    a_factor = args.a_factor
    if a_factor is None and robust is not None:
        a_factor = "search"
    if a_factor == "search" and robust is None:
        raise UnderactError("--a-factor: 'search' needs --robust (the set it is searched over)")
    loop = _loop_from_args(args, entry)
    if loop.name == "rig" and args.a_factor is None:
        a_factor = None  # the hardware design's a_factor, adapted by its estimator
    res = tune(args.scenarios, plant=args.plant, u_max=args.u_max, budget=args.budget,
               seed=args.seed, dt=args.dt, t_final=args.t_final, saturate=args.saturate,
               robust=robust, a_factor=a_factor, a_estimator=args.a_estimator,
               log=lambda msg: print(msg, file=sys.stderr), loop=loop)
    p = res.params
    print(f"best design after {res.evaluations} evaluations: lambda = {p['lambda']:.4g} 1/s, "
          f"spread = {p['spread']:.4g}, Gamma = {p['gamma']:.3g}, a_factor = "
          f"{p['a_factor']:.4g}, a_estimator = {res.design.a_estimator:g} 1/s; beta = "
          f"{[round(b, 4) for b in res.design.beta]}")
    why = ("not every draw balanced" if loop.name == "rig"
           else "a run failed to settle or exceeded u_max")
    print(f"score {res.score:.4g} (start {res.start_score:.4g}); "
          f"{'feasible' if res.feasible else f'NOT feasible ({why})'}")
    if not res.feasible and args.t_final is not None:
        _hint_short_horizon(False, False, args.t_final)
    best = min(res.history, key=lambda h: h["score"])
    unit = entry.plant_class.input_unit
    if loop.name == "rig":
        print(f"rig: balanced {best['balanced']}/{best['runs']} of the draws (Wilson 95 % "
              f"interval {best['wilson_low']:.3f} - {best['wilson_high']:.3f}), median "
              f"residual |q_u| {_fmt(best['median_residual_q_u'], '.3g')} rad, "
              f"{best['diverged']} diverged, amplifier clipped "
              f"{[round(100 * v, 2) for v in best['saturated_fraction']]} % of the time")
    else:
        print(f"settling times {best['settling_times']} s, peak |u| {best['peak_abs_u']:.4g} "
              f"{unit}, saturated fraction {[round(v, 4) for v in best['saturated_fraction']]}")
    meta = {"version": __version__, "plant": args.plant, "scenarios": list(args.scenarios),
            "u_max": args.u_max if args.u_max is not None else "none",
            "saturate": args.saturate, "budget": args.budget, "seed": args.seed,
            "score": res.score, "start_score": res.start_score, "feasible": res.feasible,
            **{k: v for k, v in p.items()}}
    meta["loop"] = loop.to_dict()
    if robust is not None and loop.name != "rig":
        print(f"robust: settled {best['settled']}/{best['runs']} of the draws at "
              f"+-{100 * robust.spread:g} % (Wilson 95 % interval {best['wilson_low']:.3f} - "
              f"{best['wilson_high']:.3f}), median settling time "
              f"{best['median_settling_time_s']} s, {best['diverged']} diverged")
        meta["designed_for"] = {**robust.to_dict(), "success_rate": best["success_rate"],
                                "wilson_low": best["wilson_low"],
                                "wilson_high": best["wilson_high"]}
    if loop.name == "rig":
        meta["designed_for"] = {**robust.to_dict(), "loop": loop.to_dict(),
                                "success": "balanced", "success_rate": best["success_rate"],
                                "wilson_low": best["wilson_low"],
                                "wilson_high": best["wilson_high"]}
    save_design(out, res.design.with_(name=out.stem), meta=meta)
    print(f"wrote {out} (use: underact run SCENARIO --controller {out})")
    return 0
