"""Regenerate ``tests/data/reference_predictions.npz`` from the shipped models.

Run after (re)training a shipped model (``src/stride/models/{unet,cnn,unet-rwi}.pt``)::

    .venv/bin/python benchmarks/make_reference_predictions.py

The file holds the input windows (``x``: ``(K, 64, 57)`` from the bundled clips, a window
every 32 frames), and for each shipped model present its predictions (``{name}``:
``(K, 64, 3)``, leg lengths) and the SHA-256 of the model file (``{name}__sha256``), so that
``tests/test_model.py`` can tell a regression from a retrained model.
"""
from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "data" / "reference_predictions.npz"
STEP = 32


def reference_windows(window: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x, clip_index, starts)``: windows every :data:`STEP` frames of each bundled clip."""
    from stride.io import SAMPLE_DIR
    from stride.features import frame_arrays, load_clip, window_inputs

    xs, clip, starts = [], [], []
    for i, path in enumerate(sorted(SAMPLE_DIR.glob("*.bvh"))):
        a = frame_arrays(load_clip(path))
        s = np.arange(1, len(a["pose"]) - window + 1, STEP)
        xs.append(window_inputs(a["pose"], a["heading"], s, window))
        clip += [i] * len(s)
        starts.append(s)
    return np.concatenate(xs), np.asarray(clip), np.concatenate(starts)


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def main() -> int:
    from stride.io import SAMPLE_DIR
    from stride.nn.model import MODELS_DIR, SHIPPED, load_network

    x, clip, starts = reference_windows()
    data = {"x": x, "clip_index": clip, "starts": starts,
            "clips": np.asarray([p.name for p in sorted(SAMPLE_DIR.glob("*.bvh"))])}
    for name in SHIPPED:
        path = MODELS_DIR / f"{name}.pt"
        if not path.exists():
            print(f"{name}: {path} not found, skipped")
            continue
        net, config = load_network(path)
        with torch.inference_mode():
            data[name] = net(torch.from_numpy(x)).numpy()
        data[f"{name}__sha256"] = np.asarray(sha256(path))
        print(f"{name}: {len(x)} windows, sha256 {data[f'{name}__sha256']}")
    if not any(n in data for n in SHIPPED):
        print("no shipped model found; nothing written")
        return 1
    OUT.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(OUT, **data)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
