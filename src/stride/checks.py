"""Argument checks shared across stride's API, so that every setting fails with one message shape:
``"<name> must be <expected>, got <value>"``."""
from __future__ import annotations

import numbers


def is_real(value) -> bool:
    """True for a real number (an ``int``, ``float`` or numpy scalar), False for a bool or anything else."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_positive_or_none(name: str, value, expected: str, none: str) -> None:
    """ValueError unless ``value`` is None or a real number above 0: ``"<name> must be <expected> above
    0 (or None: <none>), got <value>"``."""
    if value is not None and not (is_real(value) and value > 0):
        raise ValueError(f"{name} must be {expected} above 0 (or None: {none}), got {value!r}")
