"""``export``: a design as self-contained C99 for the rig, with its proof on request."""

from __future__ import annotations

from pathlib import Path

from .._version import __version__
from ..errors import UnderactError
from ._common import (
    _add_loop_options,
    _check_controllers,
    _loop_from_args,
    _number_arg,
    _seed_arg,
    command,
    dt_option,
    given,
    plant_option,
    t_final_option,
)
from ._tables import _align, _fmt


def _options_export(sp) -> None:
    sp.add_argument("design", metavar="DESIGN",
                    help="controller name (see 'underact list') or .toml design file")
    plant_option(sp)
    _add_loop_options(sp, spread=False)
    sp.add_argument("--out", required=True, metavar="DIR",
                    help="folder for PREFIX.h, PREFIX.c, PREFIX_sil.c and export.json")
    sp.add_argument("--prefix", default="ua_ctrl",
                    help="C identifier that starts every name in the files (default: "
                         "%(default)s)")
    dt_option(sp)
    sp.add_argument("--check", action="store_true",
                    help="compile the files (every warning an error) and prove them: the C "
                         "against the library on the engine's recorded readings, and software "
                         "in the loop against the engine's rig loop, nominal and sampled rigs")
    sp.add_argument("--scenario", default="near-upright",
                    help="--check: the start of the runs (default: %(default)s)")
    sp.add_argument("--sampled", type=_number_arg("--sampled", int, lambda v: v >= 0,
                                                  "an integer >= 0"), default=8, metavar="N",
                    help="--check: rigs drawn beside the nominal one (default: %(default)s)")
    sp.add_argument("--seed", type=_seed_arg(), default=0, help="--check: the draws' seed (default: 0)")
    t_final_option(sp, default=10.0, help="--check: simulated time of each run, s (default: "
                                          "%(default)g)")
    sp.add_argument("--cc", default="cc", help="--check: the C compiler (default: %(default)s)")


@command("export", _options_export,
         help="a design as self-contained C99 for the rig (init, step, reset; no heap, nothing "
              "beyond <math.h>), translated from the hooks the engine compiles; --check proves it")
def cmd_export(args) -> int:
    from ..controllers.files import make_controller
    from ..export import compare_with_engine, compile_export, dry_run, export_c, sil_outcomes
    from ..jsonsafe import dumps
    from ..registry import plant_entry

    entry = plant_entry(args.plant)
    if not given(args, "loop"):
        args.loop = "rig"
    if args.loop != "rig":
        raise UnderactError("--loop: a controller is exported for the rig loop (--loop rig)")
    if any(args.sensor_noise):
        raise UnderactError("--sensor-noise: the exported controller reads encoder counts; "
                            "the noise is the rig's, not the controller's")
    loop = _loop_from_args(args, entry, spread=False)
    _check_controllers([args.design], args.plant, warn=False)
    ctrl = make_controller(args.design, args.plant)
    ex = export_c(ctrl, args.plant, loop, dt=args.dt, prefix=args.prefix,
                  design_name=Path(args.design).stem if args.design.endswith(".toml")
                  else args.design)
    out = Path(args.out)
    paths = ex.write(out)
    p = ex.parts
    record = {"version": __version__, "design": args.design, "plant": args.plant,
              "loop": loop.to_dict(), "dt": args.dt, "substeps": p.substeps,
              "sample_period_s": p.period, "prefix": args.prefix,
              "controller": ctrl.to_dict(), "translated": list(ex.functions),
              "files": [x.name for x in paths]}
    print(f"{args.design} on {args.plant}: {1.0 / p.period:g} Hz, {p.substeps} RK4 steps of "
          f"{args.dt:g} s per sample, {p.w0.size} controller states, amplifier "
          f"+-{p.motor.nominal.v_max:g} V")
    print(f"translated from the engine's hooks: {', '.join(ex.functions)}")
    if args.check:
        sc = entry.scenario(args.scenario)
        exe = compile_export(out, args.prefix, cc=args.cc)
        cmp = compare_with_engine(ex, exe, sc.x0, t_final=args.t_final)
        print(f"the C against the library's compiled law on the engine's readings "
              f"({cmp['samples']} samples, {args.scenario}): max |du| / max |u| = "
              f"{cmp['max_rel_u']:.2g}, max |dV| / max |V| = {cmp['max_rel_volts']:.2g}")
        rows = sil_outcomes(ex, exe, sc.x0, n_sampled=args.sampled, seed=args.seed,
                            t_final=args.t_final)
        table = [[r["rig"], _yes(r["engine_balanced"], r["engine_diverged"]),
                  _yes(r["sil_balanced"], r["sil_diverged"]), _fmt(r["engine_peak_volts"], ".3g"),
                  _fmt(r["sil_peak_volts"], ".3g"), _fmt(r["max_abs_dq_u"], ".2g")]
                 for r in rows]
        print(f"software in the loop ({args.scenario}, {args.t_final:g} s): the compiled C in "
              f"its own process against the engine's rig loop")
        print(_align(["rig", "engine", "C in the loop", "engine peak V", "C peak V",
                      "max |dq_u| (rad)"], table))
        same = sum(r["engine_balanced"] == r["sil_balanced"] for r in rows)
        print(f"same outcome on {same} of {len(rows)} rigs")
        dry = dry_run(exe, p.period)
        print(f"dry run (docs/deploy.md): arm at count 0, pendulum held at +10 / -10 counts for "
              f"0.1 s: the step answers {dry[10]:+.3g} V / {dry[-10]:+.3g} V")
        record["check"] = {"scenario": args.scenario, "compare": cmp, "sil": rows,
                           "dry_run_volts": {"+10": dry[10], "-10": dry[-10]}}
    (out / "export.json").write_text(dumps(record, indent=2))
    print(f"wrote {', '.join(str(x) for x in paths)} and {out / 'export.json'}")
    if args.check and same != len(rows):
        print("note: the outcomes differ on some rigs (the C compensates the back-EMF with "
              "the velocity estimate, held over the sample; the engine's rig loop with the "
              "true velocity); see docs/deploy.md")
    return 0


def _yes(balanced: bool, diverged: bool) -> str:
    return "balanced" if balanced else ("diverged" if diverged else "not balanced")

