"""Ship a trained run as a packaged model: strip the optimizer state, export and verify ONNX.

    python scripts/ship_model.py runs/unet-all/best.pt unet
writes src/stride/models/unet.pt and unet.onnx.
"""
import json
import sys
from pathlib import Path

import torch

from stride.nn.export import export_onnx


def _with_history(init: Path) -> Path:
    """The checkpoint a run started from, with its history: for a `stride export` .onnx (which
    keeps none), the .pt beside it that it was exported from."""
    return init.with_suffix(".pt") if init.suffix == ".onnx" and init.with_suffix(".pt").exists() else init


def main() -> None:
    src, name = Path(sys.argv[1]), sys.argv[2]
    out = Path(__file__).resolve().parents[1] / "src" / "stride" / "models"
    out.mkdir(parents=True, exist_ok=True)
    ckpt = torch.load(src, map_location="cpu", weights_only=False)
    for key in ("optimizer", "rng"):
        ckpt.pop(key, None)
    # A fine-tune keeps where it started: follow the chain of --init checkpoints (read before the
    # shipped file, possibly one of them, is overwritten), oldest first.
    init, chain = ckpt["config"].get("train", {}).get("init"), []
    while init and Path(init).exists():
        start = torch.load(_with_history(Path(init)), map_location="cpu", weights_only=False)
        label = str(init)
        if Path(init).resolve().parent == out.resolve() and Path(init).stem == name:  # about to be replaced
            label += f" (the shipped {name} before this one)"
        chain.insert(0, {"checkpoint": label, "config": start["config"], "history": start.get("history", [])})
        if start.get("init_chain"):  # a shipped fine-tune already carries its own chain
            chain[:0] = start["init_chain"]
            break
        init = start["config"].get("train", {}).get("init")
    # A run started from a shipped file that has since been replaced by a later stage lists stages
    # twice (the shipped copies and their runs): keep each stage once, at its last place.
    last = {json.dumps(c["history"], sort_keys=True): i for i, c in enumerate(chain)}
    chain = [c for i, c in enumerate(chain) if last[json.dumps(c["history"], sort_keys=True)] == i]
    if chain:
        ckpt["init_chain"] = chain
    torch.save(ckpt, out / f"{name}.pt")
    export_onnx(out / f"{name}.pt", out / f"{name}.onnx")
    h = ckpt.get("history", [])
    best = min(h, key=lambda r: r["val_loss"]) if h else {}
    print(f"{name}: epoch {ckpt.get('epoch')}, best val {best.get('val_loss')}, "
          f"{sum(r.get('seconds', 0) for r in h) / 60:.1f} min, {sum(r.get('windows', 0) for r in h)} windows"
          + "".join(f" after {len(c['history'])} epochs of {c['checkpoint']}" for c in reversed(chain)))
    run_plot = src.parent / "loss.png"
    if run_plot.exists():
        (out.parents[2] / "docs" / "results" / f"loss_{name}.png").write_bytes(run_plot.read_bytes())


if __name__ == "__main__":
    main()
