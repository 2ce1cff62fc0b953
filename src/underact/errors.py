"""Exceptions raised for a user's mistakes, each naming the field and the allowed range."""

from __future__ import annotations

__all__ = ["UnderactError", "NormalFormError", "ConfigError", "DivergenceError"]


class UnderactError(Exception):
    """Base class of underact's own errors."""


class NormalFormError(UnderactError, ValueError):
    """A state lies outside the region where the normal form (eq. 7-9) exists."""


class ConfigError(UnderactError, ValueError):
    """A configuration value is out of its allowed range."""


class DivergenceError(UnderactError, RuntimeError):
    """A simulation diverged (raised only where a caller asks for it)."""
