"""Command-line interface: a thin layer over the library.

    underact reproduce [--plant NAME] [--out DIR]    the paper's scenarios, table and figures
    underact run SCENARIO [--controller tuned|paper] [...]   one run
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from ._version import __version__
from .controllers.presets import CONTROLLER_PRESETS
from .errors import UnderactError
from .plants.rotary_pendulum import MODELS, PLANT_PRESETS
from .scenarios import SCENARIOS

__all__ = ["main", "format_table"]

REPRODUCE_RUNS = [(s, c) for s in ("paper-1", "paper-2", "near-upright") for c in ("tuned",
                                                                                     "paper")]


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error and exit code 2."""

    def error(self, message: str):  # noqa: D401
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive_float(name: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(v) or v <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be finite and > 0, got {text!r}")
        return v

    return parse


def _fmt(v, spec: str = ".4g") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def format_table(rows: list[dict]) -> str:
    """Plain-text table of run summaries (the columns of ``underact reproduce``)."""
    cols = [("scenario", "scenario"), ("controller", "controller"), ("settled", "settled"),
            ("settling_time_s", "settling time (s)"), ("peak_abs_u", "peak |u| (N·m)"),
            ("control_energy", "∫u² dt"), ("final_theta_hat_norm", "final ‖Θ̂‖"),
            ("divergence", "divergence")]
    table = []
    for r in rows:
        div = "-"
        if r.get("diverged"):
            div = f"{r['divergence_reason']} at t = {r['divergence_time_s']:.4g} s"
        table.append([_fmt(r.get(k)) if k != "divergence" else div for k, _ in cols])
    heads = [h for _, h in cols]
    widths = [max(len(h), *(len(row[i]) for row in table)) for i, h in enumerate(heads)]
    line = "  ".join(h.ljust(w) for h, w in zip(heads, widths, strict=True))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in table]
    return "\n".join(out)


def _markdown_table(rows: list[dict]) -> str:
    text = format_table(rows).splitlines()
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

    out = Path(args.out)
    cfg_dir = out / "configs"
    cfg_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results, rows = {}, []
    for sc, ctrl in REPRODUCE_RUNS:
        res = run_scenario(sc, plant=args.plant, controller=ctrl, dt=args.dt,
                           t_final=args.t_final, progress=_progress(args))
        results[(sc, ctrl)] = res
        row = {"scenario": sc, "controller": ctrl, **res.summary()}
        rows.append(row)
        (cfg_dir / f"{sc}_{ctrl}.json").write_text(json.dumps(
            {"config": res.config, "metrics": res.metrics.to_dict()}, indent=2))
    summary = {"version": __version__, "plant": args.plant, "runs": rows}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    write_paper_figures(out, results[("paper-1", "tuned")], results[("paper-2", "tuned")], {
        "near-upright, tuned": results[("near-upright", "tuned")],
        "paper-1, tuned": results[("paper-1", "tuned")],
    })
    (out / "table.md").write_text(_markdown_table(rows) + "\n")
    wall = time.perf_counter() - t0
    print(f"underact {__version__}: paper scenarios on {args.plant} (dt = {args.dt:g} s)")
    print(format_table(rows))
    print(f"\nwrote {out}/summary.json, fig2-fig5.png, finite_time.png, table.md, configs/ "
          f"({wall:.1f} s)")
    return 0


def cmd_run(args) -> int:
    from .plotting import figure_states
    from .scenarios import run_scenario, simulate_from_config

    if args.config:
        try:
            cfg = json.loads(Path(args.config).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise UnderactError(f"--config: cannot read {args.config}: {exc}") from None
        res = simulate_from_config(cfg.get("config", cfg), progress=_progress(args))
        name = f"{res.config.get('scenario', 'run')}_{res.config.get('controller_name', 'x')}"
    else:
        if args.scenario is None:
            raise UnderactError("run: give a SCENARIO or --config FILE")
        res = run_scenario(args.scenario, plant=args.plant, controller=args.controller,
                           dt=args.dt, t_final=args.t_final, damping=args.damping,
                           model=args.model, progress=_progress(args),
                           literal_disturbance=args.literal_disturbance)
        name = f"{args.scenario}_{args.controller}"
    row = {"scenario": res.config.get("scenario"), "controller": res.config.get(
        "controller_name"), **res.summary()}
    print(format_table([row]))
    if args.out:
        out = Path(args.out)
        res.save(out, name)
        fig = figure_states(res, "θ, φ")
        fig.savefig(out / f"{name}.png", dpi=120)
        print(f"wrote {out}/{name}.npz, {name}.json, {name}.png")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="underact", description="Finite-time adaptive RBFNN control of "
                "underactuated systems (Ghommam & Chemori 2017), faithful and repaired.")
    p.add_argument("--version", action="version", version=f"underact {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def common(sp):
        sp.add_argument("--plant", default="qube-servo-2", choices=sorted(PLANT_PRESETS),
                        help="parameter set of PARAMETERS.md (default: %(default)s)")
        sp.add_argument("--dt", type=_positive_float("--dt"), default=1e-4,
                        help="RK4 step in seconds (default: %(default)g)")
        sp.add_argument("--t-final", type=_positive_float("--t-final"), default=None,
                        help="simulated time in seconds (default: the scenario's, 10 s)")
        sp.add_argument("--no-progress", action="store_true",
                        help="hide the progress bar (shown only on a terminal)")

    r = sub.add_parser("reproduce", help="run the paper's scenarios with both presets; "
                       "write table, summary.json, figures and configs")
    common(r)
    r.add_argument("--out", default="results", help="output directory (default: %(default)s)")
    r.set_defaults(func=cmd_reproduce)

    s = sub.add_parser("run", help="run one scenario")
    s.add_argument("scenario", nargs="?", choices=sorted(SCENARIOS), metavar="SCENARIO",
                   help=f"one of: {', '.join(SCENARIOS)}")
    common(s)
    s.add_argument("--controller", default="tuned", choices=CONTROLLER_PRESETS,
                   help="controller preset (default: %(default)s)")
    s.add_argument("--damping", action="store_true", help="include viscous damping Dr, Dp")
    s.add_argument("--model", default="reduced", choices=MODELS,
                   help="pendulum model: eq. (61) or the slender rigid body (default: "
                        "%(default)s)")
    s.add_argument("--literal-disturbance", action="store_true",
                   help="use the paper's literal F_d = 1 N·m sin 2t instead of 0.2 mgl")
    s.add_argument("--config", default=None, metavar="FILE",
                   help="re-run from a saved configuration (configs/*.json of reproduce)")
    s.add_argument("--out", default=None, help="write trajectory, config and a figure here")
    s.set_defaults(func=cmd_run)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (UnderactError, ValueError) as exc:
        print(f"underact: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
