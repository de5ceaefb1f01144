"""Ship a trained run as a packaged model: strip the optimizer state, export and verify ONNX.

    python scripts/ship_model.py runs/unet-all/best.pt unet
writes src/stride/models/unet.pt and unet.onnx.
"""
import sys
from pathlib import Path

import torch

from stride.export import export_onnx

src, name = Path(sys.argv[1]), sys.argv[2]
out = Path(__file__).resolve().parents[1] / "src" / "stride" / "models"
out.mkdir(parents=True, exist_ok=True)
ckpt = torch.load(src, map_location="cpu", weights_only=False)
for key in ("optimizer", "rng"):
    ckpt.pop(key, None)
init = ckpt["config"].get("train", {}).get("init")
if init and Path(init).exists():  # a fine-tune: keep where it started (read before it is overwritten)
    start = torch.load(init, map_location="cpu", weights_only=False)
    ckpt["init_history"] = start.get("init_history", []) + start.get("history", [])
    ckpt["init_config"] = start["config"]
torch.save(ckpt, out / f"{name}.pt")
export_onnx(out / f"{name}.pt", out / f"{name}.onnx")
h = ckpt.get("history", [])
best = min(h, key=lambda r: r["val_loss"]) if h else {}
print(f"{name}: epoch {ckpt.get('epoch')}, best val {best.get('val_loss')}, "
      f"{sum(r.get('seconds', 0) for r in h) / 60:.1f} min, {sum(r.get('windows', 0) for r in h)} windows"
      + (f" (after {len(ckpt['init_history'])} epochs of {init})" if "init_history" in ckpt else ""))
run_plot = src.parent / "loss.png"
if run_plot.exists():
    (out.parents[2] / "docs" / "results" / f"loss_{name}.png").write_bytes(run_plot.read_bytes())
