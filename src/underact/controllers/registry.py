"""Controllers by name, and design files (TOML) that ``tune`` writes and every command reads.

Names: ``tuned`` (default), ``paper``, ``lqr``, ``backstepping``, ``sliding-mode``; or the
path of a ``.toml`` design file.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import tomli_w

from ..errors import ConfigError
from ..plants.rotary_pendulum import RotaryPendulumParams
from .baselines import LQRController, Saturated, SlidingModeController, SlidingModeDesign
from .finite_time import FiniteTimeController, FiniteTimeDesign
from .presets import TUNED_POLES, preset_design

__all__ = ["CONTROLLER_NAMES", "make_controller", "controller_from_dict", "save_design",
           "load_design", "sliding_mode_preset"]

CONTROLLER_NAMES = ("tuned", "paper", "lqr", "backstepping", "sliding-mode")


def sliding_mode_preset(plant: str) -> SlidingModeDesign:
    """Sliding surface on the tuned design's three slowest poles, its fastest as reaching rate."""
    poles = sorted(TUNED_POLES.get(plant, TUNED_POLES["qube-servo-2"]), key=lambda p: -p.real)
    # thin boundary layer: inside it the switching gain eta/Phi = 500 is 4x the reaching rate
    return SlidingModeDesign(surface_poles=tuple(poles[:3]), k=float(-poles[3].real), eta=50.0,
                             phi=0.1)


def make_controller(name: str, plant: str, nominal: RotaryPendulumParams, *,
                    u_max: float | None = None):
    """A controller by name (or design file) for a named plant, optionally saturated."""
    if name in ("tuned", "paper"):
        ctrl = FiniteTimeController(preset_design(name, plant), nominal, warn=False)
    elif name == "backstepping":
        d = preset_design("tuned", plant).with_(tau=0.0, name="backstepping")
        ctrl = FiniteTimeController(d, nominal, warn=False)
    elif name == "lqr":
        ctrl = LQRController(nominal)
    elif name == "sliding-mode":
        ctrl = SlidingModeController(nominal, sliding_mode_preset(plant))
    elif name.endswith(".toml"):
        ctrl = controller_from_dict(load_design(name), nominal)
    else:
        raise ConfigError(f"controller: unknown controller {name!r}; choose one of "
                          f"{', '.join(CONTROLLER_NAMES)} or a .toml design file")
    return Saturated(ctrl, u_max) if u_max is not None else ctrl


def controller_from_dict(d: dict, nominal: RotaryPendulumParams):
    """Rebuild a controller from its ``to_dict()`` (as saved in a run's configuration)."""
    d = dict(d)
    u_max = d.pop("u_max", None)
    kind = d.get("kind", "finite-time")
    if kind == "finite-time":
        ctrl = FiniteTimeController(FiniteTimeDesign.from_dict(d), nominal, warn=False)
    elif kind == "lqr":
        ctrl = LQRController(nominal, Q=d.get("Q"), R=d.get("R"))
    elif kind == "sliding-mode":
        poles = tuple(complex(p) if isinstance(p, str) else float(p) for p in d["surface_poles"])
        ctrl = SlidingModeController(nominal, SlidingModeDesign(
            surface_poles=poles, k=d["k"], eta=d["eta"], phi=d["phi"],
            name=d.get("name", "sliding-mode")), phi_min=d.get("phi_min"))
    else:
        raise ConfigError(f"controller kind: unknown {kind!r}")
    return Saturated(ctrl, u_max) if u_max is not None else ctrl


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
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"controller file {path}: cannot read: {exc}") from None
    if "controller" not in doc:
        raise ConfigError(f"controller file {path}: no [controller] table")
    return doc["controller"]
