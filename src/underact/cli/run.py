"""The commands that run scenarios: ``reproduce`` (the paper's, with figures) and ``run``."""

from __future__ import annotations

import json
import time
from pathlib import Path

from .._version import __version__
from ..errors import UnderactError
from ..plants.rotary_pendulum import MODELS
from ..registry import plant_entry
from ._common import (
    _add_loop_options,
    _check_controllers,
    _hint_short_horizon,
    _loop_from_args,
    _positive_float,
    _progress,
    command,
    given,
    option_name,
    scenario_options,
)
from ._tables import _fmt, _markdown_table, format_table


def _options_reproduce(sp) -> None:
    scenario_options(sp)
    sp.add_argument("--controller", default="tuned", metavar="NAME|FILE",
                    help="the repaired controller to run beside 'paper': a name or a .toml "
                         "design file from 'underact tune' (default: %(default)s)")
    sp.add_argument("--out", default="results", help="output directory (default: %(default)s)")


@command("reproduce", _options_reproduce,
         help="run the paper's scenarios with both presets; write table, summary.json, figures and "
              "configs")
def cmd_reproduce(args) -> int:
    from ..plotting import write_paper_figures
    from ..scenarios import run_scenario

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
    from ..scenarios import run_scenario_mujoco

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


def _options_run(sp) -> None:
    sp.add_argument("scenario", nargs="?", metavar="SCENARIO",
                    help="a scenario of the plant (see 'underact list')")
    scenario_options(sp)
    sp.add_argument("--controller", default=None, metavar="NAME|FILE",
                    help="tuned, paper, lqr, backstepping, sliding-mode, or a .toml design "
                         "file (default: the loop's default design, 'underact list')")
    _add_loop_options(sp, spread=False)
    sp.add_argument("--u-max", type=_positive_float("--u-max"), default=None,
                    help="actuator saturation |u| <= U (N·m); none by default")
    sp.add_argument("--damping", action="store_true", help="include viscous damping Dr, Dp")
    sp.add_argument("--model", default=None, choices=MODELS,
                    help="rotary pendulum model: eq. (61) 'reduced' (default) or the slender "
                         "rigid body")
    sp.add_argument("--literal-disturbance", action="store_true",
                    help="use the paper's literal F_d = 1 N·m sin 2t instead of 0.2 mgl")
    sp.add_argument("--physics", choices=("underact", "mujoco"), default="underact",
                    help="which physics runs the plant (mujoco: the rigid body, --model rigid)")
    sp.add_argument("--config", default=None, metavar="FILE",
                    help="re-run from a saved configuration (configs/*.json of reproduce)")
    sp.add_argument("--out", default=None, help="write trajectory, config and a figure here")


def _replay(args):
    """``run --config FILE``: the saved run again, exactly (any other option is an error)."""
    from ..scenarios import simulate_from_config

    also = (["SCENARIO"] if args.scenario is not None else []) + [option_name(d) for d in given(
        args, "plant", "dt", "t_final", "controller", "u_max", "loop", "rate", "delay",
        "sensor_noise", "damping", "model", "literal_disturbance", "physics")]
    if also:
        raise UnderactError(f"--config: replays a saved run exactly; {', '.join(also)} "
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
    return res, f"{res.config.get('scenario', 'run')}_{res.config.get('controller_name', 'x')}"


def _run_scenario(args):
    """``run SCENARIO``: the scenario in the loop the options name (None: it ran on MuJoCo
    and printed its metrics)."""
    from ..controllers.presets import default_controller
    from ..scenarios import run_scenario

    if args.scenario is None:
        raise UnderactError("run: give a SCENARIO or --config FILE")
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
        _run_on_mujoco(args)
        return None, None
    res = run_scenario(args.scenario, plant=args.plant, controller=args.controller,
                       dt=args.dt, t_final=args.t_final, damping=args.damping,
                       model=args.model, progress=_progress(args),
                       literal_disturbance=args.literal_disturbance, u_max=args.u_max,
                       loop=loop)
    return res, f"{args.scenario}_{res.config['controller_name']}"


@command("run", _options_run,
         help="run one scenario")
def cmd_run(args) -> int:
    from ..plotting import figure_states, position_symbols

    res, name = _replay(args) if args.config else _run_scenario(args)
    if res is None:
        return 0
    row = {"scenario": res.config.get("scenario"), "controller": res.config.get(
        "controller_name"), **res.summary()}
    print(format_table([row]))
    m = res.metrics
    if (res.config.get("loop") or {}).get("name") == "rig":
        from ..observers.rig import balance_residual_column

        q_u = balance_residual_column(m.keys())
        print(f"rig loop, the nominal unit: balanced = {m.get('balanced')} (|q_u| < 0.05 rad "
              f"over the last second; max |q_u| there {_fmt(m[q_u] if q_u else None, '.3g')}"
              f" rad), amplifier clipped {100 * (m.get('saturated_fraction') or 0):.1f} % of "
              f"the time")
    if m.saturated_fraction:
        print(f"saturated {100 * m.saturated_fraction:.1f} % of the time")
    _hint_short_horizon(m.settled, m.diverged, float(res.config.get("t_final", 0.0)))
    if (res.config.get("controller") or {}).get("kind") == "finite-time":
        from ..analysis.finite_time import lemma1_bound
        from ..controllers.files import controller_from_dict
        from ..registry import kind_class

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
