"""The README is the short version a newcomer reads to the end: its two commands first,
every command of the CLI in its table, and every page it links to present."""

import re
from pathlib import Path

from underact.cli import ORDER
from underact.cli._common import COMMANDS

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_short_and_starts_with_the_two_commands():
    lines = README.splitlines()
    assert len(lines) <= 200
    block = README.split("```bash\n", 1)[1].split("```", 1)[0].splitlines()
    assert block[0].endswith("pip install . && underact reproduce --out results")
    assert block[1].endswith("pip install '.[test]' && python -m pytest")


def test_every_command_in_the_table_with_its_help():
    rows = dict(re.findall(r"^\| `underact ([\w-]+)` \| (.*) \|$", README, re.M))
    assert list(rows) == list(ORDER)
    for name, text in rows.items():
        assert text.replace("\\|", "|") == COMMANDS[name].help


def test_every_linked_page_exists():
    for target in re.findall(r"\]\((docs/[^)#]+)(?:#[^)]*)?\)", README):
        assert (ROOT / target).exists(), target
