"""What every command shares: the parser class and its default sentinel, the command
registry, the option types and the options several commands take."""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass

from ..errors import UnderactError
from ..registry import plant_names

DEFAULT_PLANT = "qube-servo-2"
DEFAULT_DT = 1e-4


class Default:
    """An option's default value as argparse stores it: an option whose value is still a
    ``Default`` after parsing was not given (:func:`resolve_defaults`). It prints as its
    value, so the help's ``%(default)s`` and ``%(default)g`` read as before."""

    __slots__ = ("value",)

    def __init__(self, value):
        self.value = value

    def __str__(self) -> str:
        return str(self.value)

    def __repr__(self) -> str:
        return repr(self.value)

    def __float__(self) -> float:
        return float(self.value)


def resolve_defaults(args: argparse.Namespace) -> argparse.Namespace:
    """Replace every :class:`Default` in ``args`` by its value and record the options that
    were given in ``args.given`` (their ``dest`` names)."""
    seen = set()
    for k, v in list(vars(args).items()):
        if isinstance(v, Default):
            setattr(args, k, v.value)
        else:
            seen.add(k)
    args.given = frozenset(seen)
    return args


def given(args, *dests: str) -> list[str]:
    """Those of ``dests`` given on the command line (after :func:`resolve_defaults`; an
    ``append`` option counts as given once it holds a value)."""
    return [d for d in dests if d in args.given and getattr(args, d) is not None]


def option_name(dest: str) -> str:
    """The option of a ``dest``: ``t_final`` -> ``--t-final``."""
    return "--" + dest.replace("_", "-")


@dataclass(frozen=True)
class Command:
    """One command: its name, its one-line help, the function adding its options and its
    handler (``args -> exit status``)."""

    name: str
    help: str
    options: object
    handler: object


COMMANDS: dict[str, Command] = {}


def command(name: str, options, *, help: str):
    """Register the decorated handler as the command ``name``, whose options ``options(sp)``
    adds to its subparser."""
    def register(handler):
        if name in COMMANDS:
            raise ValueError(f"command {name!r} registered twice")
        COMMANDS[name] = Command(name, help, options, handler)
        return handler

    return register


# --- options several commands take ---------------------------------------------------------
def plant_option(sp, *, default=DEFAULT_PLANT, help: str | None = None) -> None:
    """``--plant`` among the registered plants (``default`` None: every plant)."""
    sp.add_argument("--plant", default=default, choices=plant_names(),
                    help=help or "plant (default: %(default)s); see 'underact list'")


def dt_option(sp) -> None:
    sp.add_argument("--dt", type=_positive_float("--dt"), default=DEFAULT_DT,
                    help="RK4 step in seconds (default: %(default)g)")


def t_final_option(sp, *, default=None, help: str | None = None) -> None:
    sp.add_argument("--t-final", type=_positive_float("--t-final"), default=default,
                    help=help or ("simulated time in seconds (default: %(default)g)"
                                  if default is not None else
                                  "simulated time in seconds (default: the scenario's)"))


def quiet_option(sp) -> None:
    sp.add_argument("--quiet", action="store_true", help="no progress lines")


def no_progress_option(sp) -> None:
    sp.add_argument("--no-progress", action="store_true",
                    help="hide the progress bar (shown only on a terminal)")


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error and exit code 2, and every option's default held as a
    :class:`Default` until :func:`resolve_defaults`, which records what was given."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")

    def add_argument(self, *args, **kwargs):
        action = super().add_argument(*args, **kwargs)
        # an "append" option builds its list on its default, and a positional's default is
        # what argparse gives when it is absent: those keep theirs (given = not None)
        if action.option_strings and action.default is not argparse.SUPPRESS and not isinstance(
                action, argparse._AppendAction) and not isinstance(action.default, Default):
            action.default = Default(action.default)
        return action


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


def _progress(args) -> bool:
    return not args.no_progress and sys.stderr.isatty()


def _add_loop_options(sp, *, spread: bool) -> None:
    """``--loop`` and the rig's options (``--rate``, ``--delay``, ``--sensor-noise`` and,
    for a study over sampled plants, ``--no-rig-spread``)."""
    from ..loops import LOOP_NAMES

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
    from ..loops import make_loop

    if args.loop == "ideal":
        rig_only = given(args, "rate", "delay", "sensor_noise", "no_rig_spread")
        if rig_only:
            raise UnderactError(f"{', '.join(option_name(d) for d in rig_only)}: options of "
                                f"--loop rig; the ideal loop has none")
        return make_loop("ideal")
    loop = make_loop("rig", rate=args.rate, delay=args.delay,
                     noise_std=tuple(args.sensor_noise),
                     spread=spread and not getattr(args, "no_rig_spread", False))
    if entry is not None:
        loop.check_entry(entry)
    return loop


def _study_controllers(args, entry, loop) -> list:
    """``--controller`` as given, else the loop's default design beside LQR."""
    from ..controllers.presets import default_controller

    return list(args.controller or [default_controller(entry, loop.name), "lqr"])


def _lanes_arg(v: str) -> int:
    from ..simulation.lanes import LANE_WIDTHS

    if v not in tuple(map(str, LANE_WIDTHS)):
        raise argparse.ArgumentTypeError(f"--lanes: must be 1 (scalar), 4 or 8, got {v!r}")
    return int(v)


def _hint_short_horizon(settled: bool, diverged: bool, t_final: float) -> None:
    """Say why a run shorter than the settling hold cannot count as settled."""
    from ..observers.standard import Settling

    hold = Settling.__dataclass_fields__["hold"].default
    if not settled and not diverged and t_final <= hold:
        print(f"note: --t-final {t_final:g} s is not longer than the {hold:g} s a run must stay "
              f"in its band to count as settled; give a longer --t-final")


def _check_controllers(names, plant: str, *, u_max: float | None = None,
                       warn: bool = True) -> None:
    """Build every controller once before any output (a bad name or design file fails here)
    and, with ``warn``, name on stderr each finite-time design whose linear analog is not
    Hurwitz."""
    from ..controllers.design import hurwitz_conditions, linear_analog_poles
    from ..controllers.files import make_controller
    from ..controllers.wrapped import unwrap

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


def _uncertainty_args(sp, *, plants: int, when: str) -> None:
    """--uncertainty and --plants: the uncertainty set of the sampled plants."""
    sp.add_argument("--uncertainty", type=_number_arg("--uncertainty", float,
                                                       lambda v: 0 < v < 1, "in (0, 1)"),
                    default=0.2, help=f"relative spread of every uncertain parameter{when} "
                                      "(default: %(default)g)")
    sp.add_argument("--plants", type=_positive_int("--plants"), default=plants,
                    help=f"number of sampled plants{when} (default: %(default)s)")


def scenario_options(sp) -> None:
    """--plant, --dt, --t-final and --no-progress of the commands that run scenarios."""
    plant_option(sp)
    dt_option(sp)
    t_final_option(sp)
    no_progress_option(sp)
