"""``stride bench``: inference speed on this machine, ONNX Runtime against eager PyTorch.

Measures, in one run and on the same clip:

* streaming: one :class:`~stride.streaming.StreamingPredictor` on one core, one push per
  frame (one network call per frame), per-frame latency p50 / p99 and frames/s;
* offline: :func:`~stride.reconstruction.predict_clip` on all cores (batched windows);
* the paper-style baseline: plain PyTorch eager inference with batch 1, one window per frame;
* FLOPs per window (analytic, 2 × conv MACs) and the fraction of one core's measured peak
  (an fp32 GEMM on one thread) that the streaming path reaches.
"""
from __future__ import annotations

import json
import os
import time

import numpy as np

from .features import load_clip, window_inputs
from .io import sample_path


def _gemm_peak_flops(threads: int = 1, n: int = 1024, repeats: int = 5) -> float:
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    t = time.perf_counter()
    for _ in range(repeats):
        a @ b
    dt = (time.perf_counter() - t) / repeats
    torch.set_num_threads(old)
    return 2 * n**3 / dt


def _demo_clip():
    """The bundled walk, run and wave clips joined end to end (about 16 s at 100 Hz)."""
    from dataclasses import replace

    clips = [load_clip(sample_path(n)) for n in ("bandai_walk", "bandai_run", "bandai_wave")]
    joints = np.concatenate([c.joints for c in clips])
    lumbar = np.concatenate([c.lumbar for c in clips])
    return replace(clips[0], joints=joints, lumbar=lumbar, name="bundled samples")


def bench(model: str = "unet", step: int | None = None, repeats: int = 3) -> dict:
    """Run every measurement; returns one JSON-ready dict."""
    import torch

    from .model import conv_macs
    from .reconstruction import DEFAULT_STEP, Runner, predict_clip
    from .streaming import StreamingPredictor

    step = step or DEFAULT_STEP
    clip = _demo_clip()
    n = clip.n_frames
    cores = os.cpu_count() or 1
    res: dict = {"model": model, "frames": n, "cores": cores, "step": step}

    # streaming, one core
    one = Runner(model, threads=1)
    res["backend"] = one.backend
    lat = []
    for _ in range(repeats):
        sp = StreamingPredictor(one, delay=one.window)
        for i in range(n):
            t = time.perf_counter()
            sp.push(clip.joints[i], clip.lumbar[i])
            lat.append(time.perf_counter() - t)
    lat_ms = np.array(lat[one.window:]) * 1e3  # frames that run the network
    res["streaming"] = {"frames_per_s": float(1e3 / lat_ms.mean()), "latency_p50_ms": float(np.percentile(lat_ms, 50)),
                        "latency_p99_ms": float(np.percentile(lat_ms, 99))}

    # offline, all cores
    allc = Runner(model, threads=cores)
    predict_clip(clip, allc, step=step)
    t = time.perf_counter()
    for _ in range(repeats):
        predict_clip(clip, allc, step=step)
    res["offline"] = {"frames_per_s": float(repeats * n / (time.perf_counter() - t)), "threads": cores}

    # eager PyTorch, batch 1 (paper-style): one window per frame
    eager = Runner(model, backend="torch", threads=1)
    a_pose = (clip.joints[:, 1:] - clip.joints[:, :1]) / clip.leg
    from .features import heading_angles

    heading = heading_angles(clip.joints)
    starts = np.arange(0, n - eager.window)
    x = window_inputs(a_pose.astype(np.float32), heading.astype(np.float32), starts, eager.window)
    torch.set_num_threads(1)
    with torch.inference_mode():
        for i in range(10):
            eager.network(torch.from_numpy(x[i:i + 1]))
        t = time.perf_counter()
        for i in range(len(x)):
            eager.network(torch.from_numpy(x[i:i + 1]))
        dt = time.perf_counter() - t
    res["eager_batch1"] = {"frames_per_s": float(len(x) / dt), "latency_ms": float(dt / len(x) * 1e3)}
    torch.set_num_threads(cores)
    with torch.inference_mode():
        t = time.perf_counter()
        for b in range(0, len(x), 512):
            eager.network(torch.from_numpy(x[b:b + 512]))
        res["eager_batched_all_cores"] = {"frames_per_s": float(len(x) / (time.perf_counter() - t))}

    flops = 2 * conv_macs(one.network, one.window)
    peak = _gemm_peak_flops(1)
    res["flops_per_window"] = int(flops)
    res["core_peak_gflops_measured"] = peak / 1e9
    res["streaming"]["fraction_of_core_peak"] = float(flops * res["streaming"]["frames_per_s"] / peak)
    res["speedup_streaming_vs_eager_batch1"] = res["streaming"]["frames_per_s"] / res["eager_batch1"]["frames_per_s"]
    res["speedup_offline_vs_eager_batch1"] = res["offline"]["frames_per_s"] / res["eager_batch1"]["frames_per_s"]
    return res


def register_cli(sub) -> None:
    p = sub.add_parser("bench", help="inference speed: streaming, offline, eager PyTorch baseline")
    p.add_argument("--model", default="unet")
    p.add_argument("--step", type=int, default=None, help="offline window step (default: the predict default)")
    p.add_argument("--json", nargs="?", const="-", default=None, metavar="FILE",
                   help="write the results as one JSON object (to FILE, or stdout without one)")

    def run(args) -> int:
        r = bench(args.model, args.step)
        s, o, e = r["streaming"], r["offline"], r["eager_batch1"]
        print(f"model {r['model']} ({r['backend']}), {r['frames']} frames, {r['cores']} cores")
        print(f"streaming (1 core):   {s['frames_per_s']:9.0f} frames/s  p50 {s['latency_p50_ms']:.3f} ms  "
              f"p99 {s['latency_p99_ms']:.3f} ms  ({100 * s['fraction_of_core_peak']:.1f}% of core peak)")
        print(f"offline ({o['threads']} cores):  {o['frames_per_s']:9.0f} frames/s  (step {r['step']})")
        print(f"eager torch batch 1:  {e['frames_per_s']:9.0f} frames/s  ({e['latency_ms']:.3f} ms/window)")
        print(f"eager torch batched:  {r['eager_batched_all_cores']['frames_per_s']:9.0f} frames/s")
        print(f"FLOPs/window {r['flops_per_window'] / 1e6:.2f} M; core peak (1-thread GEMM) "
              f"{r['core_peak_gflops_measured']:.1f} GFLOP/s")
        print(f"speed-up vs eager batch 1: streaming {r['speedup_streaming_vs_eager_batch1']:.1f}x, "
              f"offline {r['speedup_offline_vs_eager_batch1']:.1f}x")
        if args.json:
            text = json.dumps(r, indent=1)
            if args.json == "-":
                print(text)
            else:
                with open(args.json, "w") as f:
                    f.write(text)
        return 0

    p.set_defaults(func=run)
