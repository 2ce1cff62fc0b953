"""``list``, ``cache`` and ``bench``: what is registered, the kernel cache, the engine's speed."""

from __future__ import annotations

import sys

from ..registry import plant_entry, plant_names
from ._common import (
    _lanes_arg,
    _positive_float,
    _positive_int,
    _seed_arg,
    command,
    dt_option,
    t_final_option,
)


def _options_list(sp) -> None:
    sp.add_argument("--loop", choices=("ideal", "rig"), default="ideal",
                    help="rig: also each plant's rig spread (what differs between two units, "
                         "with its source) and track limit")


@command("list", _options_list,
         help="the plants, their scenarios and the controllers, one line each")
def cmd_list(args) -> int:
    from ..analysis.compare import default_controllers
    from ..registry import controller_entry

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
        from ..controllers.presets import default_controller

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
    from ..registry import controller_names

    shown = default_controllers()
    for name in shown + [n for n in controller_names() if n not in shown]:
        print(f"  {name:16s} {controller_entry(name).description}")
    return 0


def _options_cache(sp) -> None:
    sp.add_argument("--clear", action="store_true", help="remove every entry")


@command("cache", _options_cache,
         help="the kernel cache: its folder, entries and size; --clear empties it")
def cmd_cache(args) -> int:
    from ..simulation.cache import cache_dir, clear_cache, entries, max_bytes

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


def _options_bench(sp) -> None:
    sp.add_argument("--runs", type=_positive_int("--runs"), default=1000,
                    help="runs in the batch (default: %(default)s)")
    t_final_option(sp, default=10.0, help="simulated seconds per run (default: %(default)g)")
    dt_option(sp)
    sp.add_argument("--wall-cap", type=_positive_float("--wall-cap"), default=20.0,
                    help="wall-time cap in seconds for each alternative (default: %(default)g)")
    sp.add_argument("--seed", type=_seed_arg(), default=0, help="seed of the random plants")
    sp.add_argument("--no-memory", action="store_true",
                    help="skip the 10 000-run memory measurement")
    sp.add_argument("--quick", action="store_true",
                    help="a smoke run in under 20 s once compiled: 20 runs of 1 s, a 1.5 s cap "
                         "per alternative, no memory probe, the environments at 64 only "
                         "(overrides --runs, --t-final, --wall-cap, --no-memory, --envs)")
    sp.add_argument("--lanes", type=_lanes_arg, default=None,
                    help="the engine's SIMD lanes: 4 or 8 runs per vector, or 1 for the scalar "
                         "path alone (default: the widest this machine runs, timed side by "
                         "side with the scalar path)")
    sp.add_argument("--warm", action="store_true",
                    help="use the kernel cache as it is (default: compile into a fresh one, "
                         "so that compile and cache-load times are those of an empty cache)")
    sp.add_argument("--envs", type=_positive_int("--envs"), nargs="*", default=[64, 1024],
                    metavar="N", help="time the Gymnasium environments (gymnasium.make_vec, "
                    "random actions) at these numbers of environments; none: skip them "
                    "(default: 64 1024)")
    sp.add_argument("--json", default=None, metavar="FILE", help="also write the numbers here")


@command("bench", _options_bench,
         help="benchmark the engine against a plain-numba yardstick, numpy, solve_ivp and "
              "python-control on the same closed loop, and the Gymnasium environments")
def cmd_bench(args) -> int:
    from ..bench import format_report, main_json, run_benchmark

    if args.quick:
        args.runs, args.t_final, args.wall_cap, args.no_memory = 20, 1.0, 1.5, True
        args.envs = [64]
    report = run_benchmark(runs=args.runs, t_final=args.t_final, dt=args.dt,
                           wall_cap=args.wall_cap, seed=args.seed, memory=not args.no_memory,
                           lanes=args.lanes, cold=not args.warm, envs=tuple(args.envs),
                           log=lambda msg: print(msg, file=sys.stderr))
    print(format_report(report))
    if args.json:
        main_json(report, args.json)
        print(f"wrote {args.json}")
    return 0
