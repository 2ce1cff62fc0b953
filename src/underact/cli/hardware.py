"""``hardware-check``: every controller under the realistic loop, on both physics."""

from __future__ import annotations

import math
import time
from pathlib import Path

from .._version import __version__
from ..registry import plant_entry
from ._common import (
    _check_controllers,
    _number_arg,
    _positive_float,
    command,
    dt_option,
    plant_option,
    quiet_option,
    t_final_option,
)
from ._tables import _align, _fmt


def _options_hardware_check(sp) -> None:
    sp.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                    help="starts to run (default: near-upright, the plant's 60 degree "
                         "start, paper-1 or large-angle, and swing-up where it has one)")
    plant_option(sp)
    sp.add_argument("--controller", action="append", metavar="NAME",
                    help="controller name or .toml design, repeatable (default: all)")
    sp.add_argument("--rate", type=_positive_float("--rate"), default=500.0,
                    help="the controller's sample rate, Hz (default: %(default)g)")
    sp.add_argument("--delay", type=int, choices=(0, 1), default=0,
                    help="a one-sample computation delay (default: none)")
    sp.add_argument("--noise", type=_number_arg("--noise", float,
                                                lambda v: math.isfinite(v) and v >= 0,
                                                "finite and >= 0"), default=0.0,
                    help="Gaussian noise on both encoder readings, rad or m (default: 0)")
    sp.add_argument("--physics", choices=("underact", "mujoco", "both"), default="both",
                    help="which physics runs the plant (default: %(default)s)")
    dt_option(sp)
    t_final_option(sp, default=10.0)
    sp.add_argument("--json", default=None, metavar="FILE", help="write the runs as JSON")
    quiet_option(sp)


@command("hardware-check", _options_hardware_check,
         help="every controller under the realistic loop (encoders, filtered velocities, a sampled "
              "controller, the motor and its amplifier, damping), on our plant and on MuJoCo")
def cmd_hardware_check(args) -> int:
    from ..analysis.hardware import BALANCE_TOL, hardware_check, realistic_loop
    from ..jsonsafe import dumps
    from ..progress import RunProgress

    entry = plant_entry(args.plant)
    scenarios = args.scenarios or ["near-upright"] + [
        s for s in ("paper-1", "large-angle") if s in entry.scenarios] + [
        s for s, sc in entry.scenarios.items() if sc.swing_up]
    for sc in scenarios:
        entry.scenario(sc)
    from ..analysis.compare import available_controllers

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
