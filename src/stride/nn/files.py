"""Where trained models live, and how a name or path becomes a file: no PyTorch needed.

A model is a checkpoint ``NAME.pt`` (PyTorch, for training, fine-tuning and ``--backend
torch``) and, beside it, its ONNX export ``NAME.onnx`` (what prediction runs, on ONNX
Runtime).  The shipped models are in :data:`MODELS_DIR`; a user's own model is any path to a
``.pt`` or ``.onnx`` file.
"""
from __future__ import annotations

import os
from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
SHIPPED = ("unet", "cnn", "unet-rwi", "unet-sources")
"""Names of the models shipped in ``stride/models/{name}.pt`` and ``.onnx``: ``unet``, ``cnn`` and
``unet-rwi`` trained on Bandai (ALL and RWI inputs), ``unet-sources`` on Bandai, LAFAN1 and CMU-on-CC."""
DEFAULT_MODEL = "unet-sources"
"""The network of the default method (``fusion``, offline and live).  Chosen by leave one source out
(docs/results.md, "Choosing the default network"), with the fusion of the time: its recipe
generalised better to a source it never saw than the Bandai-only ``unet`` (CMU-on-CC 6.9 against
10.0 %, the Xsens take 10.6 against 11.7 %), at 6.7 cm after 5 m on the Bandai test split (``unet``:
6.6 cm).  With today's fusion the recipe still wins on the mean of those sources (5.8 against
6.5 %), but ``unet`` does better on the other rigs (2.5 against 3.3 %) and on the Bandai test split
(6.3 against 6.9 cm)."""


def resolve_model_path(path_or_name: str | os.PathLike) -> Path:
    """A model file (``.pt`` or ``.onnx``), or a shipped model's file for a name in :data:`SHIPPED`.

    For a shipped name the checkpoint ``.pt`` is returned when it is installed, else the
    ``.onnx`` export.

    Raises:
        FileNotFoundError: naming the shipped models (and which of them are installed).
    """
    p = Path(path_or_name)
    if p.is_file():
        return p
    name = str(path_or_name)
    if name in SHIPPED:
        for suffix in (".pt", ".onnx"):
            if (MODELS_DIR / f"{name}{suffix}").is_file():
                return MODELS_DIR / f"{name}{suffix}"
    present = [n for n in SHIPPED if (MODELS_DIR / f"{n}.pt").is_file() or (MODELS_DIR / f"{n}.onnx").is_file()]
    raise FileNotFoundError(
        f"{name}: no such model file, and not an installed model; stride ships the models "
        f"{', '.join(SHIPPED)} (installed here: {', '.join(present) or 'none'}, in {MODELS_DIR})")
