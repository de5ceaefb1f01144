"""Optional dependencies: a clear one-line error, naming the extra to install, when one is missing.

The core install (``pip install stride``) predicts, evaluates, inspects, relays and benchmarks
the ONNX models.  Training, ONNX export, ``--backend torch`` and the eager-PyTorch baseline of
``stride bench`` need PyTorch, from the ``train`` extra.
"""
from __future__ import annotations

import importlib

EXTRAS = {"torch": "train", "onnx": "train"}
"""Module → the extra of ``pyproject.toml`` that installs it."""


class MissingDependencyError(ImportError):
    """An optional dependency is not installed; the message says which extra installs it."""


def require(module: str, feature: str) -> None:
    """Import ``module``, or raise :class:`MissingDependencyError` naming the extra that installs it.

    Args:
        module: top-level module name, e.g. ``"torch"``.
        feature: what needs it, for the message, e.g. ``"stride train"``.
    """
    try:
        importlib.import_module(module)
    except ImportError:
        extra = EXTRAS.get(module, module)
        raise MissingDependencyError(
            f"{feature} needs {module}, which is not installed: pip install 'stride[{extra}]' "
            f"(in a checkout: pip install -e '.[{extra}]')") from None
