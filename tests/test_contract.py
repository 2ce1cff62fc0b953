"""The part contract (underact.parts.CONTRACT) is executable: a part class that declares
hooks of the wrong name, number or arguments fails where it declares them, with the hook's
name and expected signature. Nothing here compiles a kernel (no engine path)."""

import re

import numpy as np
import pytest

import underact.parts as parts
from underact.errors import ConfigError
from underact.parts import CONTRACT, Hooks, hook


@hook
def _two(a, b):
    return 0.0


@hook
def _seven(a, b, c, d, e, f, g):
    return 0.0, 0.0


def test_the_docstring_table_is_the_contract():
    doc = parts.__doc__
    rows = {"normal form": "normal form", "controller": "controller", "plant": "plant",
            "disturbance": "disturbance", "element": "element", "sensor": "sensor",
            "observer": "observer"}
    assert set(rows) == set(CONTRACT)
    for kind, specs in CONTRACT.items():
        for s in specs:
            # the table writes each hook as name(args) [-> returns]
            assert f"``{s.signature()}``" in doc, (kind, s.signature())


def test_every_part_class_of_the_package_declares_its_kinds_hooks():
    import underact.sensors.lab  # noqa: F401  (the parts not imported by the package)
    from underact.registry import controller_names  # noqa: F401

    seen = set()
    for cls in _part_classes():
        h = cls.__dict__["hooks"]
        assert isinstance(h, Hooks)
        assert set(h.functions) == {s.name for s in CONTRACT[h.kind]}
        seen.add(h.kind)
    assert seen == set(CONTRACT)  # every kind has at least one built-in part


def _part_classes():
    import importlib
    import pkgutil

    import underact

    for m in pkgutil.walk_packages(underact.__path__, "underact."):
        if m.name.endswith((".cli", ".__main__")):
            continue
        mod = importlib.import_module(m.name)
        for obj in vars(mod).values():
            if isinstance(obj, type) and isinstance(obj.__dict__.get("hooks"), Hooks) \
                    and obj.__module__ == mod.__name__:
                yield obj


def test_a_misspelt_hook_fails_where_the_class_declares_it():
    with pytest.raises(ConfigError, match=re.escape("'aply' is not a hook of a element; its "
                                                    "hooks are sample(k, t, u, x, c, d, p); "
                                                    "apply(t, u, x, c, d, p, dc)")):
        class Broken:
            hooks = Hooks("element", {"sample": _seven, "aply": _seven})


@pytest.mark.parametrize("kind, functions, message", [
    ("element", {"sample": _seven}, "missing apply(t, u, x, c, d, p, dc) -> (u_out, flag)"),
    ("disturbance", {"force": _seven}, "disturbance hook force (in tests.test_contract): "
     "_seven(a, b, c, d, e, f, g) takes 7 arguments; expected force(t, p) -> fd"),
    ("disturbance", {"force": _two.py_func}, "is not compiled; decorate it with "
     "underact.parts.hook (force(t, p) -> fd)"),
    ("controller", {"law": _seven, "check": _two}, None),  # the right shape: accepted
    ("contoller", {}, "kind 'contoller' is not a kind of part"),
    ("plant", ["rhs"], "give a dict of hook name -> compiled function"),
])
def test_each_way_a_declaration_can_be_wrong(kind, functions, message):
    if message is None:
        assert Hooks(kind, functions)["law"] is _seven
        return
    with pytest.raises(ConfigError, match=re.escape(message)):
        Hooks(kind, functions)


def test_defaults_and_star_args_are_refused():
    @hook
    def with_default(t, p=None):
        return 0.0

    with pytest.raises(ConfigError, match="other than positional arguments"):
        Hooks("disturbance", {"force": with_default})


def test_a_part_in_the_wrong_role_is_named():
    from underact import plant_params, simulate
    from underact.elements.saturation import Saturation
    from underact.plants import RotaryPendulum

    plant = RotaryPendulum(plant_params("qube-servo-2"))

    class NotAController:  # an element's hooks in the controller's place
        hooks = Saturation.hooks
        name = "x"
        n_states = 0
        normal_form = plant.normal_form()

        def packed(self):
            return np.zeros(0)

        def scratch_size(self):
            return 0

        def initial_state(self):
            return np.zeros(0)

    with pytest.raises(ConfigError, match=re.escape("controller: its class's `hooks` must be "
                                                    "a controller's")):
        simulate(plant, NotAController(),
                 [0.0, 0.0, 0.1, 0.0], t_final=0.01)


def test_the_lab_sensors_meet_the_sensor_protocol():
    from underact.sensors.lab import LabSensors

    assert isinstance(LabSensors(period=0.002), parts.Sensor)
    assert not isinstance(object(), parts.Sensor)
