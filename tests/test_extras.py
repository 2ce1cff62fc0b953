"""What only some commands need is an extra (pyproject's optional dependencies), and a
missing one is named with the pip command that installs it."""

import sys
import tomllib
from pathlib import Path

import pytest

from underact.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def test_dask_and_sympy_are_extras_and_the_tests_install_every_extra():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = " ".join(meta["dependencies"])
    assert "dask" not in core and "sympy" not in core and "mujoco" not in core
    extras = meta["optional-dependencies"]
    assert {"dask", "symbolic", "mujoco", "envs", "all", "test"} <= set(extras)
    assert "underact[all]" in extras["test"]


def test_a_missing_dask_names_its_extra(monkeypatch):
    from underact.analysis.montecarlo import connect

    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails
    with pytest.raises(ConfigError, match=r"--scheduler: .*pip install 'underact\[dask\]'"):
        connect("tcp://127.0.0.1:1")


def test_a_missing_sympy_names_its_extra(monkeypatch):
    from underact import symbolic

    monkeypatch.setitem(sys.modules, "sympy", None)
    with pytest.raises(ConfigError, match=r"pip install 'underact\[symbolic\]'"):
        symbolic._sympy()
