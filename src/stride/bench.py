"""``stride bench``: inference speed on this machine, ONNX Runtime against eager PyTorch.

Measures, in one run and on the same clip:

* streaming: one :class:`~stride.prediction.streaming.StreamingPredictor` on one core at the default delay
  and window stride, one push per frame: per-push latency p50 / p99 / max, frames/s, and how
  many 100 Hz streams one core sustains;
* the relay: :class:`~stride.live.RelayCore` on the bundled walk sent as a pose-only VMC stream
  (parsing, forward kinematics, the default method live, forwarding), with the feet planted (the
  default) and without: frames/s on one core;
* offline: :func:`~stride.prediction.core.predict_clip` on all cores (batched windows);
* the paper-style baseline: plain PyTorch eager inference with batch 1, one window per frame;
* FLOPs per window (analytic, 2 × conv MACs) and the fraction of one core's measured peak
  (an fp32 GEMM on one thread) that the streaming path reaches.
"""
from __future__ import annotations

import json
import os
import time

import numpy as np

from stride.extras import MissingDependencyError, require
from stride.features import load_clip, window_inputs
from stride.io import sample_path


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
    """Run every measurement; returns one JSON-ready dict.

    The eager-PyTorch baseline (and the FLOP count, from the PyTorch model) needs the
    ``train`` extra; without it those entries are absent and ``"eager_skipped"`` says why.
    """
    from stride.prediction.core import DEFAULT_STEP, Runner

    step = step or DEFAULT_STEP
    clip = _demo_clip()
    cores = os.cpu_count() or 1
    res: dict = {"model": model, "frames": clip.n_frames, "cores": cores, "step": step}
    one = Runner(model, threads=1)
    res["backend"] = one.backend
    res["streaming"] = _bench_streaming(clip, one, repeats, method="unet")  # the network part
    if one.n_contacts:  # the default method, live
        res["streaming_default_method"] = _bench_streaming(clip, one, repeats)
    res["relay"] = _bench_relay(one, repeats)
    res["offline"] = _bench_offline(clip, Runner(model, threads=cores), step, repeats)
    res["offline"]["threads"] = cores
    try:
        require("torch", "the eager-PyTorch baseline of stride bench")
    except MissingDependencyError as e:
        res["eager_skipped"] = str(e)
        return res
    res.update(_bench_eager(clip, Runner(model, backend="torch", threads=1), cores))
    s = res["streaming"]  # one window per `stride` frames
    s["fraction_of_core_peak"] = float(res["flops_per_window"] / s["stride"] * s["frames_per_s"]
                                       / (res["core_peak_gflops_measured"] * 1e9))
    res["offline"]["fraction_of_peak_all_cores"] = float(res["flops_per_window"] / step * res["offline"]["frames_per_s"]
                                                         / (res["core_peak_gflops_measured"] * 1e9 * cores))
    res["speedup_streaming_vs_eager_batch1"] = res["streaming"]["frames_per_s"] / res["eager_batch1"]["frames_per_s"]
    res["speedup_offline_vs_eager_batch1"] = res["offline"]["frames_per_s"] / res["eager_batch1"]["frames_per_s"]
    return res


def _bench_streaming(clip, runner, repeats: int, method: str | None = None) -> dict:
    """One :class:`~stride.prediction.streaming.StreamingPredictor` at the default delay and stride, one push
    per frame: per-push latency (p50, p99, max), frames/s, and the 100 Hz streams one core sustains."""
    from stride.prediction.streaming import DEFAULT_DELAY, StreamingPredictor

    lat = []
    for _ in range(repeats):
        sp = StreamingPredictor(runner, delay=DEFAULT_DELAY, method=method)
        run = []
        for i in range(clip.n_frames):
            t = time.perf_counter()
            sp.push(clip.joints[i], clip.lumbar[i])
            run.append(time.perf_counter() - t)
        lat += run[runner.window:]  # from the first window on (before it, pushes only store)
    lat_ms = np.array(lat) * 1e3
    fps = float(1e3 / lat_ms.mean())
    return {"method": sp.method, "delay": sp.delay, "stride": sp.stride, "frames_per_s": fps, "streams_100hz_per_core": fps / 100.0,
            "latency_p50_ms": float(np.percentile(lat_ms, 50)), "latency_p99_ms": float(np.percentile(lat_ms, 99)),
            "latency_max_ms": float(lat_ms.max())}


def _bench_relay(runner, repeats: int) -> dict:
    """:class:`~stride.live.RelayCore` (sockets left out, a simulated clock) on the bundled walk sent at
    100 Hz with its root stripped, with the feet planted and without, alternately (a noisy machine
    then slows both alike): the best of ``repeats`` passes each, frames/s and 100 Hz streams per core."""
    from stride.live import RelayCore, VMCReplayer

    rep = VMCReplayer(sample_path("bandai_walk"), strip_root=True)
    packets = [rep.bundle(i) for i in range(rep.n_frames)]
    best = {"feet_planted": np.inf, "root_only": np.inf}
    for _ in range(repeats):
        for key in best:
            relay = RelayCore(runner, status_every=None, sink=lambda data: None, plant_feet=key == "feet_planted")
            t = time.perf_counter()
            for i, data in enumerate(packets):
                relay.handle_packet(data, i / 100.0)
            relay.flush()
            best[key] = min(best[key], time.perf_counter() - t)
    return {key: {"frames_per_s": len(packets) / s, "streams_100hz_per_core": len(packets) / s / 100.0}
            for key, s in best.items()}


def _bench_offline(clip, runner, step: int, repeats: int) -> dict:
    """:func:`~stride.prediction.core.predict_clip` on all cores: frames/s."""
    from stride.prediction.core import predict_clip

    predict_clip(clip, runner, step=step)
    t = time.perf_counter()
    for _ in range(repeats):
        predict_clip(clip, runner, step=step)
    return {"frames_per_s": float(repeats * clip.n_frames / (time.perf_counter() - t))}


def _bench_eager(clip, eager, cores: int) -> dict:
    """Plain PyTorch eager inference (paper-style): batch 1, one window per frame; then batched."""
    import torch

    from stride.features import heading_angles
    from stride.nn.model import conv_macs

    n = clip.n_frames
    a_pose = (clip.joints[:, 1:] - clip.joints[:, :1]) / clip.leg
    heading = heading_angles(clip.joints)
    starts = np.arange(0, n - eager.window)
    x = window_inputs(a_pose.astype(np.float32), heading.astype(np.float32), starts, eager.window)
    res: dict = {}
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
    res["flops_per_window"] = int(2 * conv_macs(eager.network, eager.window))
    res["core_peak_gflops_measured"] = _gemm_peak_flops(1) / 1e9
    return res


def register_cli(sub) -> None:
    p = sub.add_parser("bench", help="inference speed: streaming, offline, eager PyTorch baseline")
    p.add_argument("--model", default="unet")
    p.add_argument("--step", type=int, default=None, help="offline window step (default: the predict default)")
    p.add_argument("--repeats", type=int, default=3, help="passes over the clip per measurement (default 3)")
    p.add_argument("--json", nargs="?", const="-", default=None, metavar="FILE",
                   help="write the results as one JSON object (to FILE, or stdout without one)")

    def run(args) -> int:
        r = bench(args.model, args.step, repeats=args.repeats)
        s, o = r["streaming"], r["offline"]
        print(f"model {r['model']} ({r['backend']}), {r['frames']} frames, {r['cores']} cores")
        peak = f"  ({100 * s['fraction_of_core_peak']:.1f}% of core peak)" if "fraction_of_core_peak" in s else ""
        print(f"streaming (1 core):   {s['frames_per_s']:9.0f} frames/s = {s['streams_100hz_per_core']:.0f} streams "
              f"at 100 Hz ({s.get('method', 'unet')}, delay {s['delay']}, a window every {s['stride']} frames); per push p50 "
              f"{s['latency_p50_ms']:.3f} ms, p99 {s['latency_p99_ms']:.3f} ms, max {s['latency_max_ms']:.3f} ms{peak}")
        share = (f", {100 * o['fraction_of_peak_all_cores']:.1f}% of {o['threads']} cores' peak"
                 if "fraction_of_peak_all_cores" in o else "")
        if "streaming_default_method" in r:
            f = r["streaming_default_method"]
            print(f"streaming, {f['method']} (1 core): {f['frames_per_s']:7.0f} frames/s = {f['streams_100hz_per_core']:.0f} "
                  f"streams at 100 Hz; per push p50 {f['latency_p50_ms']:.3f} ms, p99 {f['latency_p99_ms']:.3f} ms, "
                  f"max {f['latency_max_ms']:.3f} ms")
        a, b = r["relay"]["feet_planted"], r["relay"]["root_only"]
        print(f"relay (1 core):       {a['frames_per_s']:9.0f} frames/s = {a['streams_100hz_per_core']:.0f} streams at "
              f"100 Hz with the feet planted (the default), {b['frames_per_s']:.0f} = {b['streams_100hz_per_core']:.0f} "
              "with --no-plant-feet; parsing, forward kinematics and forwarding included")
        print(f"offline ({o['threads']} cores):  {o['frames_per_s']:9.0f} frames/s  (step {r['step']}{share})")
        if "eager_skipped" in r:
            print(f"eager PyTorch baseline skipped: {r['eager_skipped']}")
        else:
            _print_eager(r)
        if args.json:
            text = json.dumps(r, indent=1)
            if args.json == "-":
                print(text)
            else:
                with open(args.json, "w") as f:
                    f.write(text)
        return 0

    p.set_defaults(func=run)


def _print_eager(r: dict) -> None:
    e = r["eager_batch1"]
    print(f"eager torch batch 1:  {e['frames_per_s']:9.0f} frames/s  ({e['latency_ms']:.3f} ms/window)")
    print(f"eager torch batched:  {r['eager_batched_all_cores']['frames_per_s']:9.0f} frames/s")
    print(f"FLOPs/window {r['flops_per_window'] / 1e6:.2f} M; core peak (1-thread GEMM) "
          f"{r['core_peak_gflops_measured']:.1f} GFLOP/s")
    print(f"speed-up vs eager batch 1: streaming {r['speedup_streaming_vs_eager_batch1']:.1f}x, "
          f"offline {r['speedup_offline_vs_eager_batch1']:.1f}x")
