"""Command-line interface: a thin layer over the library.

Each command is a handler and a function adding its options, side by side in one module
of this package (``run``, ``studies``, ``hardware``, ``info``), registered with
:func:`._common.command`; the options several commands share come from the helpers of
``_common``. An option's default is held as a sentinel until the handler runs, so a handler
asks whether an option was *given* (``args.given``) instead of comparing it with its default.

    underact reproduce [--plant NAME] [--out DIR]    the paper's scenarios, table and figures
    underact run SCENARIO [--controller NAME|FILE] [--loop ideal|rig] ...   one run
    underact compare | analyze | montecarlo | rerun | robustness | roa | tune ...   studies
    underact hardware-check [SCENARIO...]            the realistic loop, on both physics
    underact export DESIGN --out DIR [--check]       the design as C99 for the rig, proven
    underact list | cache | bench                    what is registered, the kernel cache, speed
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .._version import __version__
from ..errors import ConfigError, UnderactError
from . import export, hardware, info, run, studies  # noqa: F401  (each registers its commands)
from ._common import COMMANDS, _Parser, resolve_defaults
from ._tables import format_table

__all__ = ["main", "format_table", "build_parser", "COMMANDS"]

# the order of the commands in ``underact --help``
ORDER = ("reproduce", "run", "compare", "tune", "analyze", "montecarlo", "rerun", "robustness",
         "hardware-check", "export", "roa", "list", "cache", "bench")


def build_parser() -> argparse.ArgumentParser:
    """The ``underact`` parser: the global options, then each registered command (in
    :data:`ORDER`) with the options its module declares beside its handler."""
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
    if set(ORDER) != set(COMMANDS):
        raise RuntimeError(f"cli.ORDER and the registered commands differ: "
                           f"{sorted(set(ORDER) ^ set(COMMANDS))}")
    for name in ORDER:
        c = COMMANDS[name]
        sp = sub.add_parser(name, help=c.help)
        c.options(sp)
        sp.set_defaults(func=c.handler)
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
    return _run(resolve_defaults(parser.parse_args(_join_negative_values(argv))))


def _run(args) -> int:
    """The command's handler, with its errors as one line on stderr and an exit status: 2
    for a bad input, 130 on Ctrl-C, 141 (quietly) when the reader of its output stops."""
    try:
        status = args.func(args)
        sys.stdout.flush()  # a closed pipe shows here, not at the interpreter's exit
        return status
    except KeyboardInterrupt:
        print("underact: interrupted; files already written are kept", file=sys.stderr)
        return 130
    except (UnderactError, ValueError) as exc:
        print(f"underact: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader stopped (underact list | head): quietly, as SIGPIPE
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes stdout
        return 141
    except OSError as exc:  # an output directory that cannot be written, a missing file
        print(f"underact: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
              file=sys.stderr)
        return 2
