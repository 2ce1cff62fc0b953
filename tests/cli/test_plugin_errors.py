"""``underact --load FILE`` with a file that fails: one message, exit 2, nothing written."""

import subprocess
import sys

import pytest

from underact.cli import main

CASES = {
    "syntax": ("x = 1\ndef broken(:\n    pass\n", "line 2: SyntaxError: invalid syntax"),
    "raises": ("import numpy as np\n\n\ndef make():\n    return np.zeros(3) @ np.zeros(4)\n\n\n"
               "make()\n", "line 5: ValueError: matmul"),
    "bad-register": ("from underact.symbolic import System\nSystem.register(None)\n",
                     "line 2: TypeError: System.register()"),
    "import": ("import no_such_module_of_the_user\n",
               "line 1: ModuleNotFoundError: No module named 'no_such_module_of_the_user'"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_failing_plugin_gives_one_message_with_file_line_and_exception(case, tmp_path, capsys):
    src, expected = CASES[case]
    plugin = tmp_path / f"{case}.py"
    plugin.write_text(src)
    out = tmp_path / "out"
    assert main(["--load", str(plugin), "run", "near-upright", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    first = err.splitlines()[0]
    assert first.startswith(f"underact: error: --load {plugin}: {plugin}, ")
    assert expected in first
    assert "underact/" not in err and "runpy" not in err  # none of the library's frames
    assert "Traceback" not in err
    assert not out.exists()  # the command never ran


def test_the_users_frames_are_listed_outermost_first(tmp_path, capsys):
    plugin = tmp_path / "deep.py"
    plugin.write_text(CASES["raises"][0])
    assert main(["--load", str(plugin), "list"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines[1].strip().startswith(f"{plugin}, line 8, in <module>: make()")
    assert lines[2].strip().startswith(f"{plugin}, line 5, in make: return")


def test_debug_shows_the_full_traceback(tmp_path):
    plugin = tmp_path / "raises.py"
    plugin.write_text(CASES["raises"][0])
    for extra, env in ((["--debug"], {}), ([], {"UNDERACT_DEBUG": "1"})):
        r = subprocess.run([sys.executable, "-m", "underact.cli", *extra, "--load", str(plugin),
                            "list"], capture_output=True, text=True,
                           env={**__import__("os").environ, **env})
        assert r.returncode == 1
        assert "Traceback (most recent call last)" in r.stderr and "runpy" in r.stderr
