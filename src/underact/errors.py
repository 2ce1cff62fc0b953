"""Exceptions raised for a user's mistakes, each naming the field and the allowed range."""

from __future__ import annotations

__all__ = ["UnderactError", "NormalFormError", "ConfigError", "NotAvailableError",
           "DivergenceError"]


class UnderactError(Exception):
    """Base class of underact's own errors."""


class NormalFormError(UnderactError, ValueError):
    """A state lies outside the region where the normal form (eq. 7-9) exists."""


class ConfigError(UnderactError, ValueError):
    """A configuration value is out of its allowed range."""


class NotAvailableError(ConfigError):
    """A named part exists, but not for this plant (a preset the plant has no design for)."""


class DivergenceError(UnderactError, RuntimeError):
    """A simulation diverged (raised only where a caller asks for it)."""


def check_fields(d, *, what: str, required: tuple = (), allowed: tuple = ()) -> dict:
    """``d`` as a dict, or a ConfigError naming the missing or unknown field of ``what``.

    ``allowed`` lists every accepted key (the required ones included); the message names
    them, so a misspelt key gets the right spelling back.
    """
    if not isinstance(d, dict):
        raise ConfigError(f"{what}: expected a table of fields, got {type(d).__name__}")
    missing = [k for k in required if k not in d]
    if missing:
        raise ConfigError(f"{what}: missing field {missing[0]!r} (required: "
                          f"{', '.join(required)})")
    unknown = sorted(k for k in d if k not in allowed)
    if unknown:
        raise ConfigError(f"{what}: unknown field {unknown[0]!r}; allowed: "
                          f"{', '.join(allowed)}")
    return d
