"""ONNX export of a trained network, normalisation included, checked against PyTorch.

``stride export MODEL -o OUT.onnx`` (or :func:`export_onnx`) writes a graph with

* input ``pose``: ``(B, T, N)`` float32 raw window features (leg lengths, see
  :func:`stride.features.window_batch`), B dynamic unless a fixed batch is asked for;
* output ``track``: ``(B, T, 3)`` float32 raw per-frame (forward, lateral, height or vertical
  displacement), leg lengths; ``(B, T, 5)`` for a network with a contact head, whose last two
  channels are the (left, right) foot contact probabilities;

and the checkpoint's config (window, target, vertical, fps, ...) as JSON in the model's
metadata (key ``stride_config``).  After writing, the file is run with ONNX Runtime on real
windows of a bundled clip and compared with PyTorch; a difference above ``atol`` raises.
"""
from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np

from stride.extras import require

OPSET = 17


def sample_windows(window: int, n_features: int, count: int = 32, seed: int = 0) -> tuple[np.ndarray, str]:
    """Real input windows ``(count, window, n_features)`` from the bundled clips, and where they came from.

    Falls back to random inputs (with a warning) only when no bundled clip can be read.
    """
    try:
        from stride.features import frame_arrays, load_clip, window_inputs
        from stride.io import SAMPLE_DIR

        xs, names = [], []
        for path in sorted(SAMPLE_DIR.glob("*.bvh")):
            a = frame_arrays(load_clip(path))
            if len(a["pose"]) > window + 1:
                starts = np.linspace(1, len(a["pose"]) - window, max(1, count // 3)).astype(np.int64)
                xs.append(window_inputs(a["pose"], a["heading"], starts, window))
                names.append(path.name)
        if xs:
            x = np.concatenate(xs)
            if x.shape[-1] == n_features:
                return np.ascontiguousarray(x[:count]), "windows of " + ", ".join(names)
        warnings.warn(f"no usable bundled clip in {SAMPLE_DIR}; checking the export on random inputs")
    except ImportError as e:  # stride.io not available (development only)
        warnings.warn(f"cannot read the bundled clips ({e}); checking the export on random inputs")
    rng = np.random.default_rng(seed)
    return rng.normal(size=(count, window, n_features)).astype(np.float32), "random inputs"


def export_onnx(checkpoint_or_name: str | os.PathLike, out_path: str | os.PathLike, batch: int | None = None,
                atol: float = 1e-4) -> Path:
    """Export a checkpoint (or shipped model name) to ONNX and verify it with ONNX Runtime.

    Args:
        checkpoint_or_name: a ``.pt`` checkpoint or ``"unet"``, ``"cnn"``, ``"unet-rwi"``.
        out_path: the ``.onnx`` file to write.
        batch: fixed batch size; ``None`` makes the batch axis dynamic.
        atol: largest allowed absolute difference from PyTorch (leg lengths).
    Returns:
        ``out_path``.
    Raises:
        RuntimeError: when ONNX Runtime and PyTorch disagree by more than ``atol``.
    """
    require("torch", "stride export")
    require("onnx", "stride export")
    import onnx
    import onnxruntime as ort
    import torch

    from stride.nn.model import load_network

    network, config = load_network(checkpoint_or_name)
    window, n = network.window, int(network.x_mean.numel())
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    dummy = torch.zeros(batch or 2, window, n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # legacy-exporter deprecation and tracer warnings
        torch.onnx.export(network, (dummy,), str(out_path), dynamo=False, opset_version=OPSET,
                          input_names=["pose"], output_names=["track"],
                          dynamic_axes=None if batch else {"pose": {0: "batch"}, "track": {0: "batch"}})
    model = onnx.load(str(out_path))
    onnx.checker.check_model(model)
    meta = model.metadata_props.add()
    meta.key, meta.value = "stride_config", json.dumps({"arch": network.arch, **config})
    onnx.save(model, str(out_path))

    x, source = sample_windows(window, n)
    if batch:
        x = np.resize(x, (batch, window, n)).astype(np.float32)
    session = ort.InferenceSession(str(out_path), providers=["CPUExecutionProvider"])
    got = session.run(["track"], {"pose": x})[0]
    with torch.inference_mode():
        want = network(torch.from_numpy(x)).numpy()
    diff = float(np.max(np.abs(got - want)))
    if not np.isfinite(diff) or diff > atol:
        raise RuntimeError(f"{out_path}: ONNX Runtime differs from PyTorch by {diff:.3g} (> {atol:g}) on {source}")
    return out_path


def register_cli(sub) -> None:
    p = sub.add_parser("export", help="export a trained model to ONNX (normalisation included), verified")
    p.add_argument("model", help="checkpoint .pt or shipped model name (unet, cnn, unet-rwi, unet-sources)")
    p.add_argument("-o", "--out", required=True, help="ONNX file to write")
    p.add_argument("--batch", type=int, default=None, help="fixed batch size (default: dynamic)")

    def run(args) -> int:
        path = export_onnx(args.model, args.out, batch=args.batch)
        print(f"{args.model} -> {path} (checked against PyTorch with ONNX Runtime)")
        return 0

    p.set_defaults(func=run)
