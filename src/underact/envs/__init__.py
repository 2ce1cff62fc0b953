"""Gymnasium environments of the library's plants, in the ``underact/`` namespace.

``import underact.envs`` registers them (Gymnasium itself is an optional dependency:
``pip install underact[envs]``); then ``gymnasium.make("underact/RotaryPendulum-v0")`` or
``gymnasium.make_vec("underact/RotaryPendulum-v0", num_envs=64,
vectorization_mode="vector_entry_point")`` for the batched one. See docs/envs.md for the
observation, action and reward of each, with units.
"""

from .core import ENV_IDS, ControllerPolicy, UnderactuatedEnv, UnderactuatedVectorEnv, register_envs

__all__ = ["UnderactuatedEnv", "UnderactuatedVectorEnv", "ControllerPolicy", "ENV_IDS",
           "register_envs"]

register_envs()
