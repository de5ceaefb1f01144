"""Training and inference throughput of the stride architectures on this machine.

    .venv/bin/python benchmarks/bench_train.py [--cache CACHE] [--device auto|cpu|cuda] [--seconds 3]

For the u-net at widths 16, 32, 64 and the CNN baseline it prints

* parameters and MFLOPs per window (T = 64; Conv1d multiply-accumulates counted
  analytically by :func:`stride.nn.model.conv_macs`, FLOPs = 2 × MACs);
* training throughput in windows/s at batch 256 and 16: a full step (window gathering with
  mirror augmentation, normalisation, forward, MSE, backward, Adam), single process;
* inference throughput in windows/s, forward only (``torch.inference_mode``), at batch 1 and 256.

Each number is the best of 5 short runs, so that other processes disturb it less.

Windows come from ``--cache`` (a ``stride prepare`` folder) or, by default, from a cache of
the bundled sample clips built in a temporary folder.
"""
from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from stride.nn.dataset import Cache, prepare
from stride.nn.model import Network, conv_macs, count_parameters
from stride.nn.train import make_batch, normalisation_stats

MODELS = (("unet", 16), ("unet", 32), ("unet", 64), ("cnn", None))
WINDOW = 64


def timed(fn, seconds: float, repeats: int = 5) -> float:
    """Seconds per call of ``fn``: the best of ``repeats`` runs of about ``seconds / repeats``
    each, after two warm-up calls (the best run is the least disturbed by other processes)."""
    fn(), fn()
    best = float("inf")
    for _ in range(repeats):
        n, t0 = 0, time.perf_counter()
        while n < 2 or time.perf_counter() - t0 < seconds / repeats:
            fn()
            n += 1
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", help="stride cache (default: the bundled clips)")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--seconds", type=float, default=3.0, help="measuring time per number")
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    args = ap.parse_args()
    dev = torch.device("cuda" if args.device == "auto" and torch.cuda.is_available() else
                       ("cpu" if args.device == "auto" else args.device))
    torch.set_num_threads(args.threads)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)

    tmp = None
    if args.cache is None:
        tmp = tempfile.TemporaryDirectory()
        prepare(Path(__file__).resolve().parents[1] / "src" / "stride" / "data", tmp.name, progress=False)
        args.cache = tmp.name
    cache = Cache.load(args.cache)
    starts = cache.window_starts(cache.clips(None), WINDOW)
    stats = normalisation_stats(cache.arrays, "cm", starts, WINDOW, "absolute", n=5000)
    rng = np.random.default_rng(0)
    name = torch.cuda.get_device_name(dev) if dev.type == "cuda" else f"{platform.processor() or 'cpu'}, {args.threads} threads"
    print(f"device: {dev} ({name}); torch {torch.__version__}; {len(starts)} windows of {WINDOW} frames from {args.cache}")
    print(f"{'model':<10} {'params':>9} {'MFLOP/win':>10} {'train b256':>11} {'train b16':>10} "
          f"{'infer b1':>9} {'infer b256':>11}   (windows/s)")

    for arch, width in MODELS:
        torch.manual_seed(0)
        net = Network(arch, {"width": width} if width else {}).to(dev)
        net.set_normalisation(*stats)
        opt = torch.optim.Adam(net.net.parameters(), lr=1e-3, weight_decay=1e-5)
        row = {}
        for bs in (256, 16):
            def step():
                x, y = make_batch(cache.arrays, "cm", rng.choice(starts, bs), WINDOW, "absolute",
                                  {"mirror": True}, rng)
                x, y = torch.from_numpy(x).to(dev), torch.from_numpy(y).to(dev)
                loss = F.mse_loss(net.net(net.normalise_x(x)), net.normalise_y(y))
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                sync()
            net.train()
            row[f"train{bs}"] = bs / timed(step, args.seconds)
        net.eval()
        for bs in (1, 256):
            x = torch.from_numpy(make_batch(cache.arrays, "cm", rng.choice(starts, bs), WINDOW, "absolute")[0]).to(dev)

            def infer():
                with torch.inference_mode():
                    net(x)
                sync()
            row[f"infer{bs}"] = bs / timed(infer, args.seconds)
        label = f"{arch}-{width}" if width else arch
        print(f"{label:<10} {count_parameters(net):>9,} {2 * conv_macs(net, WINDOW) / 1e6:>10.2f} "
              f"{row['train256']:>11,.0f} {row['train16']:>10,.0f} {row['infer1']:>9,.0f} {row['infer256']:>11,.0f}",
              flush=True)
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
