"""Command-line interface: a thin layer over the library.

    underact reproduce [--plant NAME] [--out DIR]    the paper's scenarios, table and figures
    underact run SCENARIO [--controller tuned|paper] [...]   one run
    underact compare [SCENARIO...] [--plant] [--out DIR] [--u-max U]   all controllers
    underact tune SCENARIO... --u-max U [--budget N] [--out FILE.toml]    gain search
    underact bench [--runs N] [--t-final T] [--lanes W] [--json FILE] engine benchmark
    underact list                                    plants, scenarios, controllers
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from ._version import __version__
from .errors import ConfigError, UnderactError
from .plants.rotary_pendulum import MODELS
from .registry import plant_entry, plant_names

__all__ = ["main", "format_table"]



class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error and exit code 2."""

    def error(self, message: str):  # noqa: D401
        self.exit(2, f"{self.prog}: error: {message}\n")


def _number_arg(name: str, cast, ok, rule: str):
    """argparse type: ``cast(text)`` that satisfies ``ok``, else a one-line error naming the rule."""
    kind = "an integer" if cast is int else "a number"

    def parse(text: str):
        try:
            v = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be {kind}, got {text!r}") from None
        if not ok(v):
            raise argparse.ArgumentTypeError(f"{name} must be {rule}, got {text!r}")
        return v

    return parse


def _positive_float(name: str):
    return _number_arg(name, float, lambda v: math.isfinite(v) and v > 0, "finite and > 0")


def _positive_int(name: str):
    return _number_arg(name, int, lambda v: v >= 1, ">= 1")


def _seed_arg(name: str = "--seed"):
    return _number_arg(name, int, lambda v: v >= 0, "an integer >= 0")


def _fmt(v, spec: str = ".4g") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def format_table(rows: list[dict], unit: str = "N·m") -> str:
    """Plain-text table of run summaries (the columns of ``underact reproduce``)."""
    cols = [("scenario", "scenario"), ("controller", "controller"), ("settled", "settled"),
            ("settling_time_s", "settling time (s)"), ("peak_abs_u", f"peak |u| ({unit})"),
            ("control_energy", "∫u² dt"), ("final_theta_hat_norm", "final ‖Θ̂‖"),
            ("divergence", "divergence")]
    table = []
    for r in rows:
        div = "-"
        if r.get("diverged"):
            div = f"{r['divergence_reason']} at t = {r['divergence_time_s']:.4g} s"
        table.append([_fmt(r.get(k)) if k != "divergence" else div for k, _ in cols])
    return _align([h for _, h in cols], table)


def _align(heads: list[str], rows: list[list[str]]) -> str:
    """Left-aligned plain-text columns with a rule under the header."""
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(heads)]
    out = ["  ".join(h.ljust(w) for h, w in zip(heads, widths, strict=True)),
           "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(out)


def _markdown_table(rows: list[dict], unit: str = "N·m") -> str:
    text = format_table(rows, unit).splitlines()
    head = [c.strip() for c in _split_cols(text[0], text[1])]
    body = [[c.strip() for c in _split_cols(t, text[1])] for t in text[2:]]
    def esc(cells):
        return [c.replace("|", "\\|") for c in cells]

    lines = ["| " + " | ".join(esc(head)) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(esc(r)) + " |" for r in body]
    return "\n".join(lines)


def _split_cols(line: str, rule: str) -> list[str]:
    cols, pos = [], 0
    for seg in rule.split("  "):
        cols.append(line[pos:pos + len(seg)])
        pos += len(seg) + 2
    return cols


def _progress(args) -> bool:
    return not args.no_progress and sys.stderr.isatty()


def cmd_reproduce(args) -> int:
    from .plotting import write_paper_figures
    from .scenarios import run_scenario

    entry = plant_entry(args.plant)
    scenarios = entry.reproduce_scenarios
    _check_controllers([args.controller, "paper"], args.plant)
    out = Path(args.out)
    cfg_dir = out / "configs"
    cfg_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results, rows = {}, []
    main_ctrl = args.controller
    for sc in scenarios:
        for key, ctrl in (("tuned", main_ctrl), ("paper", "paper")):
            res = run_scenario(sc, plant=args.plant, controller=ctrl, dt=args.dt,
                               t_final=args.t_final, progress=_progress(args))
            results[(sc, key)] = res
            name = res.config["controller_name"] if ctrl.endswith(".toml") else ctrl
            row = {"scenario": sc, "controller": name, **res.summary()}
            rows.append(row)
            (cfg_dir / f"{sc}_{name}.json").write_text(json.dumps(
                {"config": res.config, "metrics": res.metrics.to_dict()}, indent=2))
    summary = {"version": __version__, "plant": args.plant, "runs": rows}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    label = rows[0]["controller"]
    first, second = scenarios[0], scenarios[1]
    decay = [s for s in ("near-upright", first) if s in scenarios]
    write_paper_figures(out, results[(first, "tuned")], results[(second, "tuned")], {
        f"{s}, {label}": results[(s, "tuned")] for s in dict.fromkeys(decay)})
    unit = entry.plant_class.input_unit
    (out / "table.md").write_text(_markdown_table(rows, unit) + "\n")
    wall = time.perf_counter() - t0
    print(f"underact {__version__}: paper scenarios on {args.plant} (dt = {args.dt:g} s)")
    print(format_table(rows, unit))
    print(f"\nwrote {out}/summary.json, fig2-fig5.png, finite_time.png, table.md, configs/ "
          f"({wall:.1f} s)")
    return 0


def _run_on_mujoco(args) -> int:
    """``run SCENARIO --physics mujoco``: the scenario's true plant on MuJoCo, the same
    controller, disturbance and observers; the metrics printed like ``run``'s."""
    from .scenarios import run_scenario_mujoco

    entry = plant_entry(args.plant)
    if "model" in entry.options and args.model != "rigid":
        raise UnderactError("--physics mujoco: MuJoCo simulates the rigid body; add --model "
                            "rigid")
    if args.out:
        raise UnderactError("--out: not written for --physics mujoco (the metrics are printed)")
    sc = entry.scenario(args.scenario)
    t0 = time.perf_counter()
    r = run_scenario_mujoco(sc, plant=args.plant, controller=args.controller, u_max=args.u_max,
                            dt=args.dt, t_final=args.t_final, damping=args.damping,
                            model=args.model, literal_disturbance=args.literal_disturbance)
    row = {"scenario": sc.name, "controller": args.controller, **r.metrics}
    print(format_table([row]))
    print(f"physics: mujoco {_mujoco_version()}, the {args.plant} rigid body at dt = "
          f"{args.dt:g} s, the controller's output held over each step "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0


def _mujoco_version() -> str:
    import mujoco

    return mujoco.__version__


def cmd_run(args) -> int:
    from .plotting import figure_states, position_symbols
    from .scenarios import run_scenario, simulate_from_config

    if args.config:
        given = [opt for opt, set_ in (
            ("SCENARIO", args.scenario is not None), ("--plant", args.plant != "qube-servo-2"),
            ("--dt", args.dt != 1e-4), ("--t-final", args.t_final is not None),
            ("--controller", args.controller is not None), ("--u-max", args.u_max is not None),
            ("--loop", args.loop != "ideal"),
            ("--damping", args.damping), ("--model", args.model is not None),
            ("--literal-disturbance", args.literal_disturbance),
            ("--physics", args.physics != "underact")) if set_]
        if given:
            raise UnderactError(f"--config: replays a saved run exactly; {', '.join(given)} "
                                f"cannot be given with it (edit the file, or run the scenario "
                                f"without --config)")
        try:
            cfg = json.loads(Path(args.config).read_text())
        except UnicodeDecodeError:
            raise UnderactError(f"--config: {args.config} is not a text (JSON) file") from None
        except (OSError, json.JSONDecodeError) as exc:
            raise UnderactError(f"--config: cannot read {args.config}: {exc}") from None
        if isinstance(cfg, dict) and "config" in cfg:
            cfg = cfg["config"]
        need = ("plant", "controller", "x0", "t_final", "dt")
        if not isinstance(cfg, dict) or not all(k in cfg for k in need):
            raise UnderactError(f"--config: {args.config} is not a run configuration (a run's "
                                f"config has the fields {', '.join(need)}); use a file from "
                                f"DIR/configs/ of 'underact reproduce' or one 'run --out' wrote")
        res = simulate_from_config(cfg, progress=_progress(args))
        name = f"{res.config.get('scenario', 'run')}_{res.config.get('controller_name', 'x')}"
    else:
        if args.scenario is None:
            raise UnderactError("run: give a SCENARIO or --config FILE")
        from .controllers.presets import default_controller

        entry = plant_entry(args.plant)
        entry.scenario(args.scenario)
        loop = _loop_from_args(args, entry, spread=False)
        if loop.name == "rig":
            for opt, bad in (("--physics mujoco", args.physics == "mujoco"),
                             ("--damping", args.damping), ("--model", args.model is not None),
                             ("--u-max", args.u_max is not None)):
                if bad:
                    raise UnderactError(f"{opt}: not with --loop rig (the rig's plant is the "
                                        f"damped rigid body and its amplifier the limit; "
                                        f"'underact hardware-check --physics mujoco' runs the "
                                        f"rig on MuJoCo)")
        args.controller = args.controller or default_controller(entry, loop.name)
        _check_controllers([args.controller], args.plant)
        if args.physics == "mujoco":
            return _run_on_mujoco(args)
        res = run_scenario(args.scenario, plant=args.plant, controller=args.controller,
                           dt=args.dt, t_final=args.t_final, damping=args.damping,
                           model=args.model, progress=_progress(args),
                           literal_disturbance=args.literal_disturbance, u_max=args.u_max,
                           loop=loop)
        name = f"{args.scenario}_{res.config['controller_name']}"
    row = {"scenario": res.config.get("scenario"), "controller": res.config.get(
        "controller_name"), **res.summary()}
    print(format_table([row]))
    if (res.config.get("loop") or {}).get("name") == "rig":
        m = res.metrics
        from .observers.rig import balance_residual_column

        q_u = balance_residual_column(m.keys())
        print(f"rig loop, the nominal unit: balanced = {m.get('balanced')} (|q_u| < 0.05 rad "
              f"over the last second; max |q_u| there {_fmt(m[q_u] if q_u else None, '.3g')}"
              f" rad), amplifier clipped {100 * (m.get('saturated_fraction') or 0):.1f} % of "
              f"the time")
    m = res.metrics
    if m.saturated_fraction:
        print(f"saturated {100 * m.saturated_fraction:.1f} % of the time")
    _hint_short_horizon(m.settled, m.diverged, float(res.config.get("t_final", 0.0)))
    if (res.config.get("controller") or {}).get("kind") == "finite-time":
        from .analysis.finite_time import lemma1_bound
        from .controllers.files import controller_from_dict
        from .registry import kind_class

        c = dict(res.config["controller"])
        nominal = c.pop("nominal_plant")
        ctrl = controller_from_dict(c, kind_class(nominal["kind"], "plant").from_dict(nominal))
        print(lemma1_bound(res, ctrl).describe())
    if args.out:
        out = Path(args.out)
        res.save(out, name)
        fig = figure_states(res, position_symbols(res))
        fig.savefig(out / f"{name}.png", dpi=120)
        print(f"wrote {out}/{name}.npz, {name}.json, {name}.png")
    return 0


def cmd_cache(args) -> int:
    from .simulation.cache import cache_dir, clear_cache, entries, max_bytes

    d = cache_dir()
    if args.clear:
        n, size = clear_cache(d)
        print(f"kernel cache {d}: removed {n} entries, {size / 1e6:.1f} MB")
        return 0
    es = entries(d)
    kinds = {"k_": "scalar kernels", "kl_": "lane kernels", "sys_": "derived systems"}
    print(f"kernel cache {d}: {len(es)} entries, {sum(e.size for e in es) / 1e6:.1f} MB "
          f"(limit {max_bytes() / 1e6:g} MB, $UNDERACT_CACHE_MAX_MB; least recently used "
          f"entries are evicted beyond it)")
    for pre, what in kinds.items():
        mine = [e for e in es if e.name.startswith(pre)]
        print(f"  {what}: {len(mine)}, {sum(e.size for e in mine) / 1e6:.1f} MB")
    return 0


def cmd_list(args) -> int:
    from .analysis.compare import default_controllers
    from .registry import controller_entry

    print("plants (--plant):")
    for name in plant_names():
        e = plant_entry(name)
        print(f"  {name:16s} {e.description}")
        d = e.designed_for
        if d:
            est = (f"adapts a ({e.tuned_a_estimator:g} 1/s)" if e.tuned_a_estimator
                   else f"a_factor {e.tuned_a_factor:g}")
            print(f"      default 'tuned': {est}; made for +-{100 * d['spread']:g} % on every "
                  f"uncertain parameter ({d.get('how', '')})")
        from .controllers.presets import default_controller

        rig_ok = e.motor is not None and e.encoder_resolution is not None
        print(f"      default design: '{default_controller(e, 'ideal')}' in --loop ideal"
              + (f", '{default_controller(e, 'rig')}' in --loop rig" if rig_ok
                 else " (no rig loop: the entry names no motor or encoders)"))
        if rig_ok and args.loop == "rig":
            for r in e.rig_spread:
                print(f"      rig spread: {r.describe()}")
            if e.track_limit is not None:
                print(f"      rig track limit: +-{e.track_limit:g} (a failure)")
        for sc in e.scenarios.values():
            print(f"      {sc.name:18s} {sc.description}")
    print("controllers (--controller, or a .toml design file):")
    from .registry import controller_names

    shown = default_controllers()
    for name in shown + [n for n in controller_names() if n not in shown]:
        print(f"  {name:16s} {controller_entry(name).description}")
    return 0


def _add_loop_options(sp, *, spread: bool) -> None:
    """``--loop`` and the rig's options (``--rate``, ``--delay``, ``--sensor-noise`` and,
    for a study over sampled plants, ``--no-rig-spread``)."""
    from .loops import LOOP_NAMES

    sp.add_argument("--loop", choices=LOOP_NAMES, default="ideal",
                    help="ideal: exact state, unlimited input, success = settled; rig: the "
                         "plant's lab loop (encoders, filtered velocities, a sampled "
                         "controller, the motor and its amplifier, damping), success = "
                         "balanced (default: %(default)s)")
    sp.add_argument("--rate", type=_positive_float("--rate"), default=500.0,
                    help="--loop rig: sample rate, Hz (default: %(default)g)")
    sp.add_argument("--delay", type=int, choices=(0, 1), default=0,
                    help="--loop rig: samples of computation delay (default: %(default)s)")
    sp.add_argument("--sensor-noise", nargs=2, type=_number_arg(
        "--sensor-noise", float, lambda v: math.isfinite(v) and v >= 0, "finite and >= 0"),
        default=(0.0, 0.0), metavar=("STD_A", "STD_U"),
        help="--loop rig: Gaussian noise on the actuated and unactuated readings (rad or m; "
             "default 0 0: encoders alone)")
    if spread:
        sp.add_argument("--no-rig-spread", action="store_true",
                        help="--loop rig: every run on the rig's nominal motor and damping "
                             "(default: each run draws the rig's spread, 'underact list "
                             "--loop rig')")


def _loop_from_args(args, entry=None, *, spread: bool = True):
    """The loop the options name; the rig's options with ``--loop ideal`` are an error, and
    so is ``--loop rig`` on a plant ``entry`` without a motor or encoders."""
    from .loops import make_loop

    if args.loop == "ideal":
        given = [o for o, v in (("--rate", args.rate != 500.0), ("--delay", args.delay != 0),
                                ("--sensor-noise", any(args.sensor_noise)),
                                ("--no-rig-spread", getattr(args, "no_rig_spread", False)))
                 if v]
        if given:
            raise UnderactError(f"{', '.join(given)}: options of --loop rig; the ideal loop "
                                f"has none")
        return make_loop("ideal")
    loop = make_loop("rig", rate=args.rate, delay=args.delay,
                     noise_std=tuple(args.sensor_noise),
                     spread=spread and not getattr(args, "no_rig_spread", False))
    if entry is not None:
        loop.check_entry(entry)
    return loop


def _study_controllers(args, entry, loop) -> list:
    """``--controller`` as given, else the loop's default design beside LQR."""
    from .controllers.presets import default_controller

    return list(args.controller or [default_controller(entry, loop.name), "lqr"])


def _lanes_arg(v: str) -> int:
    from .simulation.lanes import LANE_WIDTHS

    if v not in tuple(map(str, LANE_WIDTHS)):
        raise argparse.ArgumentTypeError(f"--lanes: must be 1 (scalar), 4 or 8, got {v!r}")
    return int(v)


def cmd_bench(args) -> int:
    from .bench import format_report, main_json, run_benchmark

    if args.quick:
        args.runs, args.t_final, args.wall_cap, args.no_memory = 20, 1.0, 1.5, True
    report = run_benchmark(runs=args.runs, t_final=args.t_final, dt=args.dt,
                           wall_cap=args.wall_cap, seed=args.seed, memory=not args.no_memory,
                           lanes=args.lanes, cold=not args.warm,
                           log=lambda msg: print(msg, file=sys.stderr))
    print(format_report(report))
    if args.json:
        main_json(report, args.json)
        print(f"wrote {args.json}")
    return 0


def cmd_compare(args) -> int:
    from .analysis.compare import (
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


def cmd_analyze(args) -> int:
    import csv

    from .analysis.robust_study import plot_study, robust_study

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
    from .jsonsafe import dumps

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


def _hint_short_horizon(settled: bool, diverged: bool, t_final: float) -> None:
    """Say why a run shorter than the settling hold cannot count as settled."""
    from .observers.standard import Settling

    hold = Settling.__dataclass_fields__["hold"].default
    if not settled and not diverged and t_final <= hold:
        print(f"note: --t-final {t_final:g} s is not longer than the {hold:g} s a run must stay "
              f"in its band to count as settled; give a longer --t-final")


def _check_controllers(names, plant: str, *, u_max: float | None = None,
                       warn: bool = True) -> None:
    """Build every controller once before any output (a bad name or design file fails here)
    and, with ``warn``, name on stderr each finite-time design whose linear analog is not
    Hurwitz."""
    from .controllers.design import hurwitz_conditions, linear_analog_poles
    from .controllers.files import make_controller
    from .controllers.wrapped import unwrap

    for name in dict.fromkeys(names):
        base = unwrap(make_controller(name, plant, u_max=u_max))[0]
        gains = getattr(base, "gains", None)
        if warn and gains is not None and not gains.hurwitz:
            why = "; ".join(hurwitz_conditions(gains.beta)) or "a pole in the right half plane"
            poles = ", ".join(f"{p:.3g}" for p in linear_analog_poles(gains.beta))
            print(f"underact: warning: {name}: gains beta = {[float(b) for b in gains.beta]} are "
                  f"not Hurwitz "
                  f"({why}; poles {poles}): the design diverges (HurwitzWarning)",
                  file=sys.stderr)


def cmd_montecarlo(args) -> int:
    import itertools

    from .analysis.montecarlo import (
        MonteCarloSpec,
        paired_comparison,
        plot_study,
        read_runs,
        run_montecarlo,
        summarize,
    )
    from .jsonsafe import dumps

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
    from .progress import RunProgress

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
        from .observers.rig import EXIT_HOLD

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
    from .simulation.lanes import path_name

    print(f"engine path of every chunk: {path_name(recorded['lanes'])} ({recorded['lanes']} "
          f"run{'s' if recorded['lanes'] > 1 else ''} per vector; recorded in manifest.json)")
    print(f"wrote {out}/runs/ (Parquet), summary.json, montecarlo.png ({wall:.1f} s)")
    return 0


def cmd_robustness(args) -> int:
    from .analysis.montecarlo import arrow_columns, write_parquet_atomic
    from .analysis.robustness_suite import plot_suite, run_suite
    from .jsonsafe import dumps
    from .progress import RunProgress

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


def cmd_hardware_check(args) -> int:
    from .analysis.hardware import BALANCE_TOL, hardware_check, realistic_loop
    from .jsonsafe import dumps
    from .progress import RunProgress

    entry = plant_entry(args.plant)
    scenarios = args.scenarios or ["near-upright"] + [
        s for s in ("paper-1", "large-angle") if s in entry.scenarios] + [
        s for s, sc in entry.scenarios.items() if sc.swing_up]
    for sc in scenarios:
        entry.scenario(sc)
    from .analysis.compare import available_controllers

    # the loop first: a plant without motor or encoders is the error to name
    loop = realistic_loop(args.plant, rate=args.rate, delay=args.delay,
                          noise_std=(args.noise, args.noise), dt=args.dt)
    controllers = args.controller or [c for c in available_controllers(args.plant)
                                      if c != "paper"] + (
        ["hardware"] if entry.hardware_poles is not None else [])
    _check_controllers(controllers, args.plant, warn=False)
    physics = ["underact", "mujoco"] if args.physics == "both" else [args.physics]
    bar = RunProgress("hardware-check", quiet=args.quiet)
    bar.start(len(scenarios) * len(controllers) * len(physics))
    t0 = time.perf_counter()
    rows = hardware_check(args.plant, controllers, scenarios, physics=physics, rate=args.rate,
                          delay=args.delay, noise_std=(args.noise, args.noise),
                          t_final=args.t_final, dt=args.dt, progress=bar)
    bar.finish()
    m = entry.motor
    print(f"{args.plant}: {args.rate:g} Hz, encoders {entry.encoder_resolution[0]:.3g} / "
          f"{entry.encoder_resolution[1]:.3g} per count, velocity filters A = 50 / 100 1/s "
          f"(Tustin), amplifier +-{m.v_max:g} V (stall {m.stall:.3g} {entry.plant_class.input_unit}), "
          f"delay {args.delay} sample(s), noise {args.noise:g}, damping on, "
          f"true plant: {getattr(loop.true_plant, 'model', 'rigid')}")
    table = [[r["scenario"], r["controller"], r["physics"],
              "yes" if r["balanced"] else ("diverged" if r["diverged"] else "no"),
              _fmt(r["peak_abs_volts"], ".3g"),
              _fmt(None if r["fraction_saturated"] is None else 100 * r["fraction_saturated"],
                   ".1f"),
              _fmt(r["rms_u_last_s"], ".3g"), _fmt(r["residual_q_u"], ".2g")] for r in rows]
    print(_align(["scenario", "controller", "physics", f"balanced (|q_u| < {BALANCE_TOL:g})",
                  "peak V", "saturated (%)", "RMS u last 1 s", "max |q_u| last 1 s"], table))
    if args.json:
        Path(args.json).write_text(dumps({"version": __version__, "plant": args.plant,
                                          "rate_hz": args.rate, "delay": args.delay,
                                          "noise_std": args.noise, "t_final": args.t_final,
                                          "dt": args.dt, "runs": rows}, indent=2))
        print(f"wrote {args.json}")
    print(f"({time.perf_counter() - t0:.1f} s)")
    return 0


def cmd_rerun(args) -> int:
    from .analysis.montecarlo import rerun_row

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
    from .simulation.lanes import path_name
    from .simulation.paths import compare_across_paths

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


def cmd_roa(args) -> int:
    from .analysis.roa import parse_axis, plot_roa, roa_map
    from .jsonsafe import dumps
    from .registry import plant_for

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
    from .progress import RunProgress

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

        from .analysis.roa import plot_roa_spread, roa_over_plants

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


def _range_arg(option: str):
    def parse(text: str):
        parts = text.split(":")
        try:
            lo, hi = (float(v) for v in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option}: expected LOW:HIGH, two numbers, got "
                                             f"{text!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
            raise argparse.ArgumentTypeError(f"{option}: need 0 <= LOW <= HIGH, got {text!r}")
        return (lo, hi)
    return parse


def _a_factor_arg(text: str):
    if text == "search":
        return text
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"--a-factor: a number > 0 or 'search', got {text!r}")
    return v


def cmd_tune(args) -> int:
    from .analysis.tune import RobustSet, tune
    from .controllers.files import save_design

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


def _uncertainty_args(sp, *, plants: int, when: str) -> None:
    """--uncertainty and --plants: the uncertainty set of the sampled plants."""
    sp.add_argument("--uncertainty", type=_number_arg("--uncertainty", float,
                                                       lambda v: 0 < v < 1, "in (0, 1)"),
                    default=0.2, help=f"relative spread of every uncertain parameter{when} "
                                      "(default: %(default)g)")
    sp.add_argument("--plants", type=_positive_int("--plants"), default=plants,
                    help=f"number of sampled plants{when} (default: %(default)s)")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="underact", description="Finite-time adaptive RBFNN control of "
                "underactuated systems (Ghommam & Chemori 2017), faithful and repaired.")
    p.add_argument("--version", action="version", version=f"underact {__version__}")
    p.add_argument("--debug", action="store_true",
                   help="show the full traceback when a --load file fails (also "
                        "UNDERACT_DEBUG=1)")
    p.add_argument("--load", action="append", metavar="FILE",
                   help="a Python file that registers your own plants or controllers "
                        "(underact.symbolic's System.register), run first; repeatable")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def common(sp):
        sp.add_argument("--plant", default="qube-servo-2", choices=plant_names(),
                        help="plant (default: %(default)s); see 'underact list'")
        sp.add_argument("--dt", type=_positive_float("--dt"), default=1e-4,
                        help="RK4 step in seconds (default: %(default)g)")
        sp.add_argument("--t-final", type=_positive_float("--t-final"), default=None,
                        help="simulated time in seconds (default: the scenario's, 10 s)")
        sp.add_argument("--no-progress", action="store_true",
                        help="hide the progress bar (shown only on a terminal)")

    r = sub.add_parser("reproduce", help="run the paper's scenarios with both presets; "
                       "write table, summary.json, figures and configs")
    common(r)
    r.add_argument("--controller", default="tuned", metavar="NAME|FILE",
                   help="the repaired controller to run beside 'paper': a name or a .toml "
                        "design file from 'underact tune' (default: %(default)s)")
    r.add_argument("--out", default="results", help="output directory (default: %(default)s)")
    r.set_defaults(func=cmd_reproduce)

    s = sub.add_parser("run", help="run one scenario")
    s.add_argument("scenario", nargs="?", metavar="SCENARIO",
                   help="a scenario of the plant (see 'underact list')")
    common(s)
    s.add_argument("--controller", default=None, metavar="NAME|FILE",
                   help="tuned, paper, lqr, backstepping, sliding-mode, or a .toml design "
                        "file (default: the loop's default design, 'underact list')")
    _add_loop_options(s, spread=False)
    s.add_argument("--u-max", type=_positive_float("--u-max"), default=None,
                   help="actuator saturation |u| <= U (N·m); none by default")
    s.add_argument("--damping", action="store_true", help="include viscous damping Dr, Dp")
    s.add_argument("--model", default=None, choices=MODELS,
                   help="rotary pendulum model: eq. (61) 'reduced' (default) or the slender "
                        "rigid body")
    s.add_argument("--literal-disturbance", action="store_true",
                   help="use the paper's literal F_d = 1 N·m sin 2t instead of 0.2 mgl")
    s.add_argument("--physics", choices=("underact", "mujoco"), default="underact",
                   help="which physics runs the plant (mujoco: the rigid body, --model rigid)")
    s.add_argument("--config", default=None, metavar="FILE",
                   help="re-run from a saved configuration (configs/*.json of reproduce)")
    s.add_argument("--out", default=None, help="write trajectory, config and a figure here")
    s.set_defaults(func=cmd_run)

    c = sub.add_parser("compare", help="every controller on every scenario, both plants: "
                       "table, compare.csv/json, overlay and decay plots")
    c.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                   help="scenarios (default: each plant's reproduce scenarios)")
    c.add_argument("--plant", default=None, choices=plant_names(),
                   help="one plant (default: every registered plant)")
    c.add_argument("--dt", type=_positive_float("--dt"), default=1e-4,
                   help="RK4 step in seconds (default: %(default)g)")
    c.add_argument("--t-final", type=_positive_float("--t-final"), default=None,
                   help="simulated time in seconds (default: the scenario's, 10 s)")
    c.add_argument("--u-max", type=_positive_float("--u-max"), default=None,
                   help="actuator saturation for every controller (N·m)")
    c.add_argument("--controller", action="append", metavar="FILE",
                   help="also compare this .toml design (repeatable)")
    c.add_argument("--out", default="compare", help="output directory (default: %(default)s)")
    c.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    _add_loop_options(c, spread=False)
    c.set_defaults(func=cmd_compare)

    t = sub.add_parser("tune", help="search lambda, spread and Gamma to minimise settling "
                       "time subject to peak |u| <= U; write a design file")
    t.add_argument("scenarios", nargs="+", metavar="SCENARIO",
                   help="one or more scenarios of the plant")
    t.add_argument("--u-max", type=_positive_float("--u-max"), default=None,
                   help="limit on peak |u| (N·m)")
    t.add_argument("--saturate", action="store_true",
                   help="simulate with the actuator clipped at --u-max (instead of penalising "
                        "peak |u| above it)")
    t.add_argument("--plant", default="qube-servo-2", choices=plant_names())
    t.add_argument("--budget", type=_positive_int("--budget"), default=40,
                   help="number of designs evaluated (default: %(default)s)")
    t.add_argument("--seed", type=_seed_arg(), default=0, help="seed of the initial simplex")
    t.add_argument("--dt", type=_positive_float("--dt"), default=1e-4)
    t.add_argument("--t-final", type=_positive_float("--t-final"), default=None)
    t.add_argument("--out", default="tuned-design.toml", help="design file to write "
                   "(default: %(default)s)")
    t.add_argument("--robust", action="store_true",
                   help="score each design over sampled plants (the same draws for all): "
                        "first the Wilson lower bound of the success rate, then the median "
                        "settling time")
    _uncertainty_args(t, plants=100, when=" with --robust")
    t.add_argument("--a-factor", type=_a_factor_arg, default=None,
                   help="the normal form's a as a multiple of the nominal one: a number, or "
                        "'search' (searched from the worst case over the set; the default "
                        "with --robust); without --robust the preset's value by default")
    t.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    t.add_argument("--a-estimator", type=_number_arg("--a-estimator", float,
                                                      lambda v: v >= 0, ">= 0"),
                   default=None, metavar="BANDWIDTH",
                   help="bandwidth (1/s) of the design's estimator of a, 0 = off (default: "
                        "the preset's)")
    _add_loop_options(t, spread=True)
    t.set_defaults(func=cmd_tune)

    an = sub.add_parser("analyze", help="a design's robustness explained: the linearised true "
                        "closed loop (input leak included) over sampled plants and the box's "
                        "vertices, beside the measured Monte Carlo outcome on the same draws")
    an.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                    help="scenarios to start from (default: near-upright); the first is the "
                         "one the divergence prediction is checked on")
    an.add_argument("--plant", default="qube-servo-2", choices=plant_names())
    an.add_argument("--controller", action="append", metavar="NAME",
                    help="controller name or .toml design, repeatable (default: tuned, "
                         "backstepping, sliding-mode, lqr; with --loop rig the rig's design "
                         "and lqr)")
    _uncertainty_args(an, plants=300, when="")
    an.add_argument("--seed", type=_seed_arg(), default=1, help="seed of the draws (default: "
                    "%(default)s)")
    an.add_argument("--dt", type=_positive_float("--dt"), default=1e-4)
    an.add_argument("--t-final", type=_positive_float("--t-final"), default=None,
                    help="horizon in s (default: the longest scenario's)")
    an.add_argument("--out", default="results/analyze", help="output folder "
                    "(default: %(default)s)")
    an.add_argument("--no-progress", action="store_true")
    _add_loop_options(an, spread=True)
    an.set_defaults(func=cmd_analyze)

    mc = sub.add_parser("montecarlo", help="Monte Carlo over sampled plants: success with "
                        "its Wilson interval, quantiles, paired comparison; a resumable "
                        "Parquet store")
    mc.add_argument("scenario", metavar="SCENARIO", help="the scenario to start from")
    mc.add_argument("--plant", default="qube-servo-2", choices=plant_names())
    mc.add_argument("--controller", action="append", metavar="NAME",
                    help="controller name or .toml design, repeatable (default: the loop's "
                         "default design, 'underact list', and lqr)")
    _add_loop_options(mc, spread=True)
    mc.add_argument("--runs", type=_positive_int("--runs"), default=1000,
                    help="sampled plants per level (default: %(default)s)")
    mc.add_argument("--uncertainty", nargs="+", default=[0.2],
                    type=_number_arg("--uncertainty", float, lambda v: 0 <= v < 1,
                                     "in [0, 1)"),
                    help="relative spread of every uncertain parameter; several values "
                         "give success against uncertainty (default: 0.2)")
    mc.add_argument("--distribution", default="uniform", choices=("uniform", "normal"),
                    help="factor 1 + u U(-1, 1) or 1 + u N(0, 1) (default: %(default)s)")
    mc.add_argument("--seed", type=_seed_arg(), default=0, help="seed of the draws")
    mc.add_argument("--chunk", type=_positive_int("--chunk"), default=250,
                    help="runs per stored chunk (default: %(default)s)")
    mc.add_argument("--dt", type=_positive_float("--dt"), default=1e-4)
    mc.add_argument("--t-final", type=_positive_float("--t-final"), default=None)
    mc.add_argument("--x0-spread", nargs="+", metavar="HALF_WIDTH", default=None,
                    type=_number_arg("--x0-spread", float, lambda v: math.isfinite(v) and v >= 0,
                                     "finite and >= 0"),
                    help="random initial states: a uniform offset in +-HALF_WIDTH (state "
                         "units) on the scenario's x0, one value for every state or one per "
                         "state")
    mc.add_argument("--disturbance", type=_range_arg("--disturbance"), default=None,
                    metavar="LOW:HIGH",
                    help="random disturbance: amplitude of F_d = A sin(omega t) uniform in "
                         "[LOW, HIGH] times the plant's disturbance scale (m g l), replacing "
                         "the scenario's")
    mc.add_argument("--no-early-exit", action="store_true",
                    help="run every run to the horizon (default: stop once settled, on the "
                         "rig once the pendulum has stayed within 0.01 rad for 2 s, balanced; "
                         "a diverged run always stops)")
    mc.add_argument("--lanes", type=_lanes_arg, default=None,
                    help="the engine path of every chunk: 4 or 8 runs per SIMD vector, or 1 "
                         "(scalar); default: this machine's choice when the study starts, "
                         "kept in the manifest for a resume (4 runs on AVX2 and AVX-512 "
                         "alike, 1 anywhere)")
    mc.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run the chunks on this Dask distributed scheduler (e.g. "
                         "tcp://10.0.0.1:8786) instead of here; this process writes them")
    mc.add_argument("--out", default="results/montecarlo", help="output folder; the same "
                    "command on the same folder resumes (default: %(default)s)")
    mc.add_argument("--quiet", action="store_true", help="no progress lines")
    mc.set_defaults(func=cmd_montecarlo)

    rr = sub.add_parser("rerun", help="run one row of a Monte Carlo study again from its own "
                        "stored configuration and compare its metrics")
    rr.add_argument("dir", metavar="DIR", help="the study's folder (--out of montecarlo)")
    rr.add_argument("run_id", type=_number_arg("RUN_ID", int, lambda v: v >= 0, ">= 0"),
                    metavar="RUN_ID")
    rr.add_argument("--controller", default=None, help="which controller's row")
    rr.add_argument("--level", type=float, default=None, help="which uncertainty level")
    rr.set_defaults(func=cmd_rerun)

    rb = sub.add_parser("robustness", help="the robustness suite: each parameter and each "
                        "damping alone, the initial angle, pulses on the pendulum, noise, "
                        "delay and the actuator, at 21 levels; a score per criterion")
    rb.add_argument("--plant", default="qube-servo-2", choices=plant_names())
    rb.add_argument("--controller", action="append", metavar="NAME",
                    help="controller name or .toml design, repeatable (default: the loop's "
                         "default design and lqr)")
    rb.add_argument("--scenario", default="near-upright",
                    help="the initial state of every criterion but initial-angle (default: "
                         "%(default)s; the suite runs on the nominal plant)")
    rb.add_argument("--criteria", nargs="+", default=None, metavar="NAME",
                    help="criterion groups (default: all: parameters, initial-angle, pulses, "
                         "noise, delay, actuator, velocity-noise, torque-noise, "
                         "torque-response, damping)")
    rb.add_argument("--levels", type=_number_arg("--levels", int, lambda v: v >= 2, ">= 2"),
                    default=21, help="levels per criterion (default: %(default)s)")
    rb.add_argument("--repetitions", type=_positive_int("--repetitions"), default=5,
                    help="random draws per level of a random criterion (default: %(default)s)")
    rb.add_argument("--pulse-max", type=_number_arg("--pulse-max", float,
                                                    lambda v: math.isfinite(v) and v >= 0,
                                                    "finite and >= 0"), default=3.0,
                    help="largest pulse peak, in m g l (default: %(default)g)")
    rb.add_argument("--seed", type=_seed_arg(), default=0)
    rb.add_argument("--dt", type=_positive_float("--dt"), default=1e-4)
    rb.add_argument("--t-final", type=_positive_float("--t-final"), default=15.0,
                    help="horizon of every run, s (default: %(default)g)")
    rb.add_argument("--out", default="results/robustness",
                    help="output folder (default: %(default)s)")
    rb.add_argument("--swing-up", action=argparse.BooleanOptionalAction, default=None,
                    help="run every controller under the plant's swing-up and catch, which "
                         "takes the pendulum up again after a fall (default: on the rig where "
                         "the plant has a swing-up, off in the ideal loop)")
    rb.add_argument("--quiet", action="store_true", help="no progress lines")
    _add_loop_options(rb, spread=False)
    rb.set_defaults(func=cmd_robustness)

    hw = sub.add_parser("hardware-check", help="every controller under the realistic loop "
                        "(encoders, filtered velocities, a sampled controller, the motor and "
                        "its amplifier, damping), on our plant and on MuJoCo")
    hw.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                    help="starts to run (default: near-upright, the plant's 60 degree "
                         "start, paper-1 or large-angle, and swing-up where it has one)")
    hw.add_argument("--plant", default="qube-servo-2", choices=plant_names())
    hw.add_argument("--controller", action="append", metavar="NAME",
                    help="controller name or .toml design, repeatable (default: all)")
    hw.add_argument("--rate", type=_positive_float("--rate"), default=500.0,
                    help="the controller's sample rate, Hz (default: %(default)g)")
    hw.add_argument("--delay", type=int, choices=(0, 1), default=0,
                    help="a one-sample computation delay (default: none)")
    hw.add_argument("--noise", type=_number_arg("--noise", float,
                                                lambda v: math.isfinite(v) and v >= 0,
                                                "finite and >= 0"), default=0.0,
                    help="Gaussian noise on both encoder readings, rad or m (default: 0)")
    hw.add_argument("--physics", choices=("underact", "mujoco", "both"), default="both",
                    help="which physics runs the plant (default: %(default)s)")
    hw.add_argument("--dt", type=_positive_float("--dt"), default=1e-4)
    hw.add_argument("--t-final", type=_positive_float("--t-final"), default=10.0)
    hw.add_argument("--json", default=None, metavar="FILE", help="write the runs as JSON")
    hw.add_argument("--quiet", action="store_true", help="no progress lines")
    hw.set_defaults(func=cmd_hardware_check)

    ro = sub.add_parser("roa", help="region of attraction: a grid over two initial "
                        "coordinates, a heat map per controller")
    ro.add_argument("scenario", metavar="SCENARIO", help="the scenario (plant, disturbance, "
                    "the other initial coordinates)")
    ro.add_argument("--plant", default="qube-servo-2", choices=plant_names())
    ro.add_argument("--controller", action="append", metavar="NAME",
                    help="controller name or .toml design, repeatable (default: tuned, lqr)")
    ro.add_argument("--grid", nargs="+", metavar="NAME:LO:HI:N",
                    help="two axes, e.g. phi:-1.4:1.4:29 phi_dot:-10:10:29 (the default)")
    ro.add_argument("--dt", type=_positive_float("--dt"), default=1e-4)
    ro.add_argument("--t-final", type=_positive_float("--t-final"), default=None)
    ro.add_argument("--plants", type=_positive_int("--plants"), default=None,
                    help="repeat the grid on this many sampled plants (how the region shrinks "
                         "with uncertainty)")
    ro.add_argument("--uncertainty", type=_number_arg("--uncertainty", float,
                                                      lambda v: 0 <= v < 1, "in [0, 1)"),
                    default=0.2, help="spread of the sampled plants (default: %(default)g)")
    ro.add_argument("--seed", type=_seed_arg(), default=0, help="seed of the sampled plants")
    ro.add_argument("--out", default="results/roa", help="output folder (default: %(default)s)")
    ro.add_argument("--quiet", action="store_true", help="no progress lines")
    _add_loop_options(ro, spread=True)
    ro.set_defaults(func=cmd_roa)

    ls = sub.add_parser("list", help="the plants, their scenarios and the controllers, one line "
                        "each")
    ls.add_argument("--loop", choices=("ideal", "rig"), default="ideal",
                    help="rig: also each plant's rig spread (what differs between two units, "
                         "with its source) and track limit")
    ls.set_defaults(func=cmd_list)

    ca = sub.add_parser("cache", help="the kernel cache: its folder, entries and size; "
                        "--clear empties it")
    ca.add_argument("--clear", action="store_true", help="remove every entry")
    ca.set_defaults(func=cmd_cache)

    b = sub.add_parser("bench", help="benchmark the engine against numpy, solve_ivp and "
                       "python-control on the same closed loop")
    b.add_argument("--runs", type=_positive_int("--runs"), default=1000,
                   help="runs in the batch (default: %(default)s)")
    b.add_argument("--t-final", type=_positive_float("--t-final"), default=10.0,
                   help="simulated seconds per run (default: %(default)g)")
    b.add_argument("--dt", type=_positive_float("--dt"), default=1e-4,
                   help="RK4 step (default: %(default)g)")
    b.add_argument("--wall-cap", type=_positive_float("--wall-cap"), default=20.0,
                   help="wall-time cap in seconds for each alternative (default: %(default)g)")
    b.add_argument("--seed", type=_seed_arg(), default=0, help="seed of the random plants")
    b.add_argument("--no-memory", action="store_true",
                   help="skip the 10 000-run memory measurement")
    b.add_argument("--quick", action="store_true",
                   help="a smoke run in under 20 s once compiled: 20 runs of 1 s, a 1.5 s cap "
                        "per alternative, no memory probe (overrides --runs, --t-final, "
                        "--wall-cap, --no-memory)")
    b.add_argument("--lanes", type=_lanes_arg, default=None,
                   help="the engine's SIMD lanes: 4 or 8 runs per vector, or 1 for the scalar "
                        "path alone (default: the widest this machine runs, timed side by "
                        "side with the scalar path)")
    b.add_argument("--warm", action="store_true",
                   help="use the kernel cache as it is (default: compile into a fresh one, "
                        "so that compile and cache-load times are those of an empty cache)")
    b.add_argument("--json", default=None, metavar="FILE", help="also write the numbers here")
    b.set_defaults(func=cmd_bench)
    return p


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--dt -1e-4`` as ``--dt=-1e-4``: argparse reads a token that starts with '-' as an
    option, so the range check never saw a negative number and said "expected one argument"."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if tok.startswith("--") and "=" not in tok and nxt is not None and nxt.startswith("-"):
            try:
                float(nxt)
            except ValueError:
                pass
            else:
                out.append(f"{tok}={nxt}")
                i += 2
                continue
        out.append(tok)
        i += 1
    return out


def _take_loads(argv: list[str]) -> tuple[list[str], list[str]]:
    """argv without its ``--load FILE`` / ``--load=FILE`` options, and those files."""
    out, loads, i = [], [], 0
    while i < len(argv):
        a = argv[i]
        if a == "--load" and i + 1 < len(argv):
            loads.append(argv[i + 1])
            i += 2
            continue
        if a.startswith("--load="):
            loads.append(a.split("=", 1)[1])
        else:
            out.append(a)
        i += 1
    return out, loads


def _load_plugin(path: str) -> None:
    """Run a user's Python file that registers plants or controllers (``System.register``,
    ``register_plant``, ...), so that every command can name them."""
    import runpy

    if not Path(path).is_file():
        raise ConfigError("no such file (give a Python file that registers plants)")
    runpy.run_path(path, run_name="underact_plugin")


def _library_file(filename: str) -> bool:
    """True for a frame of underact itself, Python's standard library or an installed package
    (a traceback through them says nothing about the user's file)."""
    import sysconfig

    if filename.startswith("<"):  # <frozen runpy>, <string>
        return True
    f = Path(filename).resolve()
    roots = [Path(__file__).resolve().parent] + [
        Path(sysconfig.get_paths()[k]).resolve() for k in ("stdlib", "platstdlib", "purelib",
                                                            "platlib")]
    return any(f.is_relative_to(r) for r in roots)


def plugin_error(path: str, exc: BaseException) -> str:
    """One message for a ``--load`` file that failed: the file, the line, the exception, then
    the user's own frames (none of underact's, the standard library's or a package's)."""
    import traceback

    if isinstance(exc, SyntaxError) and exc.filename:
        where, frames = f"{exc.filename}, line {exc.lineno}", []
        text = (exc.text or "").strip()
        msg = f"SyntaxError: {exc.msg}" + (f": {text}" if text else "")
    else:
        frames = [f for f in traceback.extract_tb(exc.__traceback__)
                  if not _library_file(f.filename)]
        where = f"{frames[-1].filename}, line {frames[-1].lineno}" if frames else path
        msg = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    lines = [f"underact: error: --load {path}: {where}: {msg}"]
    if len(frames) > 1:  # the path through the user's own code, outermost first
        lines += [f"  {f.filename}, line {f.lineno}, in {f.name}: {(f.line or '').strip()}"
                  for f in frames]
    lines.append("  (--debug or UNDERACT_DEBUG=1 shows the full traceback)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the command line (``argv`` without the program name; ``sys.argv`` by default) and
    return the exit status: 0, 2 for a bad input (one line on stderr), 130 on Ctrl-C."""
    argv = list(sys.argv[1:] if argv is None else argv)
    argv, loads = _take_loads(argv)
    debug = "--debug" in argv or os.environ.get("UNDERACT_DEBUG", "") not in ("", "0")
    for path in loads:  # a user's plants, registered before the choices of --plant are made
        if not Path(path).is_file():
            print(f"underact: error: --load {path}: no such file (give a Python file that "
                  f"registers plants)", file=sys.stderr)
            return 2
        try:
            _load_plugin(path)
        except Exception as exc:  # anything the user's file raises, a SyntaxError too
            if debug:
                raise
            print(plugin_error(path, exc), file=sys.stderr)
            return 2
    parser = build_parser()
    args = parser.parse_args(_join_negative_values(argv))
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("underact: interrupted; files already written are kept", file=sys.stderr)
        return 130
    except (UnderactError, ValueError) as exc:
        print(f"underact: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output directory that cannot be written, a missing file
        print(f"underact: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
              file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
