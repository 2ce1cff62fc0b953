"""Controllers by name, and design files (TOML) that ``tune`` writes and every command reads.

Names are the registered controllers (``underact list``: ``tuned`` by default, ``paper``,
``lqr``, ``backstepping``, ``sliding-mode``, ...) or the path of a ``.toml`` design file.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import tomli_w

from ..errors import ConfigError
from ..registry import controller_entry, kind_class, plant_entry
from .finite_time import FiniteTimeDesign
from .wrapped import Saturated, Wrapped

__all__ = ["make_controller", "controller_from_dict", "save_design", "load_design",
           "COMPARE_ORDER"]

# the order of the comparison tables; any other registered controller follows
COMPARE_ORDER = ("tuned", "tuned-nominal", "paper", "lqr", "backstepping", "sliding-mode")


def make_controller(name: str, plant: str, nominal=None, *, u_max: float | None = None):
    """A controller by name (or design file) for a named plant, optionally saturated.

    ``nominal`` (parameters) defaults to the plant's nominal parameters.
    """
    entry = plant_entry(plant)
    nominal = entry.params() if nominal is None else nominal
    if name.endswith(".toml"):
        ctrl = controller_from_dict(load_design(name), nominal)
    else:
        ctrl = controller_entry(name).build(entry, nominal)
    return Saturated(ctrl, u_max) if u_max is not None else ctrl


def controller_from_dict(d: dict, nominal):
    """Rebuild a controller from its ``to_dict()`` (as saved in a run's configuration)."""
    d = dict(d)
    u_max = d.pop("u_max", None)
    elements = d.pop("elements", [])
    ctrl = kind_class(d.get("kind", "finite-time"), "controller").from_dict(d, nominal)
    els = [kind_class(e["kind"], "element").from_dict(e) for e in elements]
    if u_max is not None:
        return Saturated(ctrl, u_max)
    return Wrapped(ctrl, *els) if els else ctrl


def save_design(path, design: FiniteTimeDesign, *, meta: dict | None = None) -> Path:
    """Write a finite-time design as TOML (grid RBFs by their levels)."""
    d = design.to_dict()
    if design.rbf.is_grid:
        d["rbf"] = {k: v for k, v in d["rbf"].items() if k != "centers"}
    d = {k: v for k, v in d.items() if v is not None}
    doc = {"controller": {"kind": "finite-time", **d}}
    if meta:
        doc["meta"] = meta
    p = Path(path)
    p.write_text(tomli_w.dumps(doc))
    return p


def load_design(path) -> dict:
    """The ``[controller]`` table of a TOML design file, as a dict.

    A file that cannot be read or parsed, or has no ``[controller]`` table, is a ConfigError.
    """
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"controller file {path}: cannot read: {exc}") from None
    if "controller" not in doc:
        raise ConfigError(f"controller file {path}: no [controller] table")
    return doc["controller"]
