"""The command-line reference, written at build time from ``underact.cli.build_parser()``.

One page per command of :data:`underact.cli.ORDER` (``cli/<command>.rst``: its help, usage
line, a table of its arguments and options with their help and defaults, and a worked
example) and ``cli/index.rst``, the table of all commands. The pages are generated, so they
cannot drift from the parser; a command without an example in :data:`EXAMPLES`, or an
example the parser refuses, is a build warning (an error under ``-W``).
"""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

CLI_DIR = "cli"  # under the source folder

# one worked example per command: real command lines (tests/test_docs_site.py parses each)
EXAMPLES: dict[str, str] = {
    "reproduce": "underact reproduce --out results",
    "run": "underact run near-upright --t-final 2",
    "compare": "underact compare near-upright --plant qube-servo-2 --t-final 5 --out compare",
    "tune": "underact tune near-upright --u-max 1 --budget 10 --out my-design.toml",
    "analyze": "underact analyze near-upright --plants 50 --out results/analyze",
    "montecarlo": "underact montecarlo near-upright --runs 200 --uncertainty 0.1 0.2 "
                  "--out results/montecarlo",
    "rerun": "underact rerun results/montecarlo 17 --controller tuned --level 0.2",
    "robustness": "underact robustness --criteria parameters --levels 5 "
                  "--out results/robustness",
    "hardware-check": "underact hardware-check near-upright --controller hardware "
                      "--physics underact",
    "export": "underact export hardware --plant qube-servo-2 --out qube_ctrl --check",
    "roa": "underact roa near-upright --controller tuned --grid phi:-1.4:1.4:15 "
           "phi_dot:-10:10:15 --out results/roa",
    "list": "underact list --loop rig",
    "cache": "underact cache",
    "bench": "underact bench --quick",
}

# what an example needs first, where it reads what another command wrote
EXAMPLE_NOTES: dict[str, str] = {
    "rerun": "It reads the study the ``montecarlo`` example writes (two controllers, two "
             "levels, so the row is named by both); ``17`` is a ``run_id`` of its table.",
}


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def _helps(parser: argparse.ArgumentParser) -> dict[str, str]:
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            return {c.dest: c.help or "" for c in a._choices_actions}
    return {}


def commands() -> list[str]:
    """The commands in the order of ``underact --help``."""
    from underact.cli import ORDER

    return list(ORDER)


_RST_SPECIAL = re.compile(r"([\\`*_|\[\]<>])")


def esc(text: str) -> str:
    """Plain text as reST: the characters reST reads as markup escaped."""
    text = _RST_SPECIAL.sub(r"\\\1", " ".join(str(text).split()))
    return "\\" + text if text[:1] in "-+#=:.0123456789" and text else text


def _default(action: argparse.Action) -> str:
    from underact.cli._common import Default

    if isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
        return ""
    d = action.default
    d = d.value if isinstance(d, Default) else d
    if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction,
                           argparse.BooleanOptionalAction)) and d in (False, None):
        return "off" if d is False else ""
    if d is None or d is argparse.SUPPRESS:
        return ""
    if isinstance(d, (list, tuple)):
        d = " ".join(str(v) for v in d)
    return f"``{d}``"


def _invocation(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    fmt = parser._get_formatter()
    if action.option_strings:
        text = fmt._format_action_invocation(action)
    else:
        text = fmt._format_args(action, fmt._get_default_metavar_for_positional(action))
    return f"``{text}``"


def _help(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    if not action.help or action.help == argparse.SUPPRESS:
        return ""
    text = parser._get_formatter()._expand_help(action)
    if action.choices is not None and not action.option_strings:
        text += f" (one of: {', '.join(map(str, action.choices))})"
    return esc(text)


def _table(parser: argparse.ArgumentParser, actions: list[argparse.Action]) -> list[str]:
    rows = [".. list-table::", "   :header-rows: 1", "   :widths: 30 55 15", "",
            "   * - argument", "     - meaning", "     - default"]
    for a in actions:
        rows += [f"   * - {_invocation(parser, a)}", f"     - {_help(parser, a)}".rstrip(),
                 f"     - {_default(a)}".rstrip()]
    return rows + [""]


def command_page(name: str, sub: argparse.ArgumentParser, help_line: str) -> str:
    """The reST text of one command's page."""
    title = f"underact {name}"
    positionals = [a for a in sub._actions if not a.option_strings]
    options = [a for a in sub._actions if a.option_strings
               and not isinstance(a, argparse._HelpAction)]
    usage = sub.format_usage().strip()
    usage = usage[len("usage: "):] if usage.startswith("usage: ") else usage
    lines = [".. This page is generated by docs/_ext/cli_pages.py: do not edit.", "",
             f".. _cli-{name}:", "", title, "=" * len(title), "", esc(help_line) + ".", ""]
    if sub.description:
        lines += [esc(sub.description), ""]
    lines += [".. code-block:: text", "", *[f"   {u}" for u in usage.splitlines()], ""]
    if positionals:
        lines += ["Arguments", "---------", "", *_table(sub, positionals)]
    if options:
        lines += ["Options", "-------", "", *_table(sub, options)]
    lines += ["Example", "-------", ""]
    if name in EXAMPLES:
        lines += [".. code-block:: console", "", f"   $ {EXAMPLES[name]}", ""]
        if name in EXAMPLE_NOTES:
            lines += [EXAMPLE_NOTES[name], ""]
    lines += ["``underact --help`` lists every command; "
              f"``underact {name} --help`` prints this page's table.", ""]
    return "\n".join(lines) + "\n"


def index_page(parser: argparse.ArgumentParser) -> str:
    """``cli/index.rst``: every command with its one-line help, and the global options."""
    helps = _helps(parser)
    lines = [".. This page is generated by docs/_ext/cli_pages.py: do not edit.", "",
             ".. _cli:", "", "Command line", "============", "",
             "``underact COMMAND [options]``: every command is a thin layer over the library "
             "(``python -m underact`` runs the same). The global options come before the "
             "command:", "", *_table(parser, [a for a in parser._actions if a.option_strings
                                              and not isinstance(a, argparse._HelpAction)]),
             ".. list-table::", "   :header-rows: 1", "   :widths: 20 80", "",
             "   * - command", "     - what it does"]
    for name in commands():
        lines += [f"   * - :ref:`{name} <cli-{name}>`", f"     - {esc(helps.get(name, ''))}"]
    lines += ["", ".. toctree::", "   :hidden:", "", *[f"   {n}" for n in commands()], ""]
    return "\n".join(lines) + "\n"


def check_examples(parser: argparse.ArgumentParser) -> list[str]:
    """What is wrong with :data:`EXAMPLES`: a command without an example, an example of a
    command that is gone, or one the parser refuses."""
    problems = []
    for name in commands():
        if name not in EXAMPLES:
            problems.append(f"the command {name!r} has no example in EXAMPLES")
    for name, line in EXAMPLES.items():
        argv = shlex.split(line)
        if name not in commands():
            problems.append(f"EXAMPLES names {name!r}, which is not a command")
            continue
        if argv[:2] != ["underact", name]:
            problems.append(f"the example of {name!r} does not start with 'underact {name}'")
            continue
        try:
            parser.parse_args(argv[1:])
        except SystemExit:
            problems.append(f"the parser refuses the example of {name!r}: {line}")
    return problems


def write_pages(srcdir: Path) -> dict[str, Path]:
    """Write ``cli/<command>.rst`` for every command and ``cli/index.rst``; return the
    paths by command (``"index"`` for the index)."""
    from underact.cli import build_parser

    parser = build_parser()
    subs, helps = _subparsers(parser), _helps(parser)
    out = Path(srcdir) / CLI_DIR
    out.mkdir(parents=True, exist_ok=True)
    pages = {name: (out / f"{name}.rst", command_page(name, subs[name], helps.get(name, "")))
             for name in commands()}
    pages["index"] = (out / "index.rst", index_page(parser))
    for path, text in pages.values():
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
    keep = {p.name for p, _ in pages.values()}
    for p in out.glob("*.rst"):
        if p.name not in keep:
            p.unlink()
    return {name: path for name, (path, _) in pages.items()}


def _config_inited(app, config) -> None:
    from sphinx.util import logging

    from underact.cli import build_parser

    write_pages(Path(app.srcdir))
    for problem in check_examples(build_parser()):
        logging.getLogger(__name__).warning("cli_pages: %s", problem)


def setup(app):
    app.connect("config-inited", _config_inited)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
