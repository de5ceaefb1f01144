"""Soak test of `stride relay` on loopback: a looping 100 Hz replay with injected faults.

    python benchmarks/soak_relay.py --minutes 10

Processes and threads (all on 127.0.0.1):

* the relay (:class:`stride.live.VMCRelay`) in its own process, as `stride relay` would run;
* a replayer (:class:`stride.live.VMCReplayer`) looping a bundled clip in real time, root
  stripped, each frame tagged with a sequence number (an extra ``/stride/soak/seq`` message the
  relay must pass through unchanged);
* a fault injector between the two: per frame, with a few % probability each, a malformed packet
  (random bytes, a truncated copy, a NaN copy, a bone message with bad arguments), a dropped
  frame, a duplicate, a swap with the next frame (reordering), a frame with an unknown bone;
  plus a gap of 60 frames every ``--gap-every`` s and a sender restart (time back to 0) every
  ``--restart-every`` s;
* a python-osc receiver standing in for the app.

The well-formed frames are those sent intact (first copy, not NaN); all of them must arrive,
once each, with a finite root.  Prints a summary; exits 1 if a well-formed frame is missing or
arrived twice, or if the relay crashed or logged an internal error.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import socket
import sys
import tempfile
import threading
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

SEQ_ADDRESS = "/stride/soak/seq"


def make_model(folder: Path) -> str:
    """A randomly initialised network of the shipped u-net's size (width 32), with an ONNX export
    beside it like the shipped models: the relay's cost does not depend on the weights."""
    import torch

    from stride.nn.model import Network, save_checkpoint

    torch.manual_seed(0)
    net = Network("unet", {"width": 32, "window": 64, "fps": 100.0, "target": "cm", "vertical": "absolute"})
    net.set_normalisation(np.zeros(57), np.full(57, 0.3), [0.012, 0.0, 1.1], [0.004, 0.002, 0.02])
    path = save_checkpoint(folder / "soak-unet32.pt", net)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(net.eval(), (torch.zeros(1, 64, 57),), str(path.with_suffix(".onnx")), dynamo=False,
                          opset_version=17, input_names=["pose"], output_names=["track"],
                          dynamic_axes={"pose": {0: "batch"}, "track": {0: "batch"}})
    return str(path)


def relay_process(conn, forward, model, delay, reorder, status_every):
    """Child process: run the relay until told to stop, then report."""
    from stride import live

    report = {"crashed": False, "traceback": None}
    try:
        relay = live.VMCRelay("127.0.0.1:0", forward, model, delay, reorder=reorder,
                              status_every=status_every, status_stream=sys.stderr)
    except Exception:
        conn.send(("error", traceback.format_exc()))
        return
    conn.send(("ready", relay.listen_address))

    def serve():
        try:
            relay.serve_forever()
        except BaseException:  # a crash of the relay itself
            report["crashed"] = True
            report["traceback"] = traceback.format_exc()

    th = threading.Thread(target=serve, name="relay")
    th.start()
    while th.is_alive() and not conn.poll(0.2):
        pass
    if th.is_alive():
        conn.recv()
        relay.stop()
        th.join(10)
    else:
        report["crashed"] = True
    t = os.times()
    report.update(stats=dict(relay.stats), latency=relay.latency_summary(), cpu_s=t.user + t.system,
                  thread_alive=th.is_alive())
    conn.send(("done", report))


class Receiver:
    def __init__(self):
        from pythonosc import dispatcher, osc_server

        from stride import live

        self.seen: dict[int, int] = {}
        self.arrival: dict[int, float] = {}
        self.bad_roots = 0
        self.frames = 0
        self._root = None
        d = dispatcher.Dispatcher()
        d.map(live.ROOT_ADDRESS, self._on_root)
        d.map(SEQ_ADDRESS, self._on_seq)
        d.set_default_handler(lambda *a: None)
        self.server = osc_server.BlockingOSCUDPServer(("127.0.0.1", 0), d)
        self.server.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.address = self.server.server_address
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()

    def _on_root(self, address, *args):
        self._root = args

    def _on_seq(self, address, seq):
        self.frames += 1
        self.seen[seq] = self.seen.get(seq, 0) + 1
        self.arrival.setdefault(seq, time.perf_counter())
        r = self._root
        if r is None or len(r) < 4 or not all(np.isfinite(r[1:4])):
            self.bad_roots += 1
        self._root = None

    def close(self):
        self.server.shutdown()
        self.server.server_close()


def corrupt(kind: str, data: bytes, rng) -> bytes:
    from pythonosc.osc_bundle import OscBundle
    from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder

    from stride import live

    if kind == "bytes":
        return bytes(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8))
    if kind == "truncated":
        return data[:int(rng.integers(1, len(data) - 1))]
    b = OscBundleBuilder(IMMEDIATELY)
    hit = False
    for m in OscBundle(data):
        if m.address == live.BONE_ADDRESS and not hit and rng.random() < 0.2:
            p = m.params
            if kind == "nan":
                m = live.build_message(live.BONE_ADDRESS, [p[0], p[1], float("nan"), *p[3:]])
            else:  # bad arguments: a string where a number belongs
                m = live.build_message(live.BONE_ADDRESS, [p[0], "x", *p[2:]], "s" * 2 + "f" * 6)
            hit = True
        b.add_content(m)
    if not hit:
        return corrupt("bytes", data, rng)
    return b.build().dgram


def with_unknown_bone(data: bytes) -> bytes:
    from pythonosc.osc_bundle import OscBundle
    from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder

    from stride import live

    b = OscBundleBuilder(IMMEDIATELY)
    for m in OscBundle(data):
        b.add_content(m)
        if m.address == live.ROOT_ADDRESS:
            b.add_content(live.build_message(live.BONE_ADDRESS, ["SoakTail", 0.0, 0.1, -0.1, 0.0, 0.0, 0.0, 1.0]))
    return b.build().dgram


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--clip", default="bandai_walk", help="bundled sample name or BVH path")
    ap.add_argument("--model", default=None,
                    help="model for the relay (default: the shipped unet if installed, else a random u-net of its size)")
    ap.add_argument("--delay", type=int, default=32)
    ap.add_argument("--reorder", type=int, default=1, help="relay reordering buffer (frames)")
    ap.add_argument("--p-malformed", type=float, default=0.02)
    ap.add_argument("--p-drop", type=float, default=0.02)
    ap.add_argument("--p-duplicate", type=float, default=0.02)
    ap.add_argument("--p-reorder", type=float, default=0.02)
    ap.add_argument("--p-unknown", type=float, default=0.01)
    ap.add_argument("--gap-every", type=float, default=60.0, help="seconds between 60-frame gaps (0: none)")
    ap.add_argument("--restart-every", type=float, default=150.0, help="seconds between sender restarts (0: none)")
    ap.add_argument("--status-every", type=float, default=30.0, help="relay status line period (s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the summary as JSON here too")
    args = ap.parse_args(argv)

    from stride import live
    from stride.io import sample_path
    from stride.nn.model import MODELS_DIR

    clip = Path(args.clip) if Path(args.clip).is_file() else sample_path(args.clip)
    tmp = tempfile.TemporaryDirectory(prefix="stride-soak-")
    model = args.model or ("unet" if (MODELS_DIR / "unet.pt").is_file() else make_model(Path(tmp.name)))
    rng = np.random.default_rng(args.seed)

    receiver = Receiver()
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=relay_process, args=(child, receiver.address, model, args.delay, args.reorder,
                                                   args.status_every), daemon=True)
    proc.start()
    kind, value = parent.recv()
    if kind != "ready":
        print(value, file=sys.stderr)
        return 1
    rep = live.VMCReplayer(clip, to=value, rate=args.rate, strip_root=True)
    n_total = int(round(args.minutes * 60 * args.rate))
    gap_period = int(args.gap_every * args.rate) if args.gap_every > 0 else 0
    restart_period = int(args.restart_every * args.rate) if args.restart_every > 0 else 0
    print(f"soak: {args.minutes:g} min at {args.rate:g} Hz, clip {clip.name} ({rep.n_frames} frames, looped), "
          f"model {Path(str(model)).name}, delay {args.delay}, reorder {args.reorder}; relay on "
          f"{value[0]}:{value[1]} -> receiver on {receiver.address[0]}:{receiver.address[1]}", flush=True)

    inj = dict.fromkeys(("bytes", "truncated", "nan", "badargs", "dropped", "gap_frames", "gaps", "duplicates",
                         "reordered", "unknown", "restarts"), 0)
    expected: set[int] = set()
    sent_at: dict[int, float] = {}
    packets = 0
    held: bytes | None = None  # a frame swapped with the next one
    base = 0                   # first frame of the current sender "session" (its time starts at 0)
    skip_until = -1
    start = time.perf_counter()

    def send(data):
        nonlocal packets
        rep.send(data)
        packets += 1

    for n in range(n_total):
        wait = start + n / args.rate - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        if restart_period and n > 0 and n % restart_period == 0:
            if held is not None:
                send(held)
                held = None
            base = n
            inj["restarts"] += 1
        if gap_period and n > 0 and n % gap_period == gap_period // 2:
            if held is not None:
                send(held)
                held = None
            skip_until = n + 60
            inj["gaps"] += 1
        if n < skip_until:
            inj["gap_frames"] += 1
            continue
        seq = live.build_message(SEQ_ADDRESS, [n], "i")
        data = rep.bundle(n % rep.n_frames, (n - base) / args.rate, extra=[seq])
        if rng.random() < args.p_unknown:
            data = with_unknown_bone(data)
            inj["unknown"] += 1
        r = rng.random()
        if r < args.p_malformed:  # a junk packet before the frame
            k = ("bytes", "truncated", "nan", "badargs")[int(rng.integers(0, 4))]
            inj[k] += 1
            send(corrupt(k, data, rng))
        if rng.random() < args.p_drop:
            inj["dropped"] += 1
            continue
        expected.add(n)
        sent_at[n] = time.perf_counter()
        if held is None and rng.random() < args.p_reorder:
            held = data
            inj["reordered"] += 1
            continue
        send(data)
        if held is not None:
            send(held)
            held = None
        if rng.random() < args.p_duplicate:
            inj["duplicates"] += 1
            send(data)
    if held is not None:
        send(held)
    sent_s = time.perf_counter() - start
    time.sleep(1.5)  # the relay forwards what it holds after 0.25 s of silence
    crashed = not proc.is_alive()
    report = {"crashed": True, "stats": {}, "latency": {}, "cpu_s": float("nan")}
    if not crashed:
        parent.send("stop")
        if parent.poll(30):
            kind, report = parent.recv()
    proc.join(10)
    time.sleep(0.2)
    receiver.close()

    received = set(receiver.seen)
    missing = sorted(expected - received)
    twice = sorted(s for s, c in receiver.seen.items() if c > 1)
    unexpected = sorted(received - expected)
    stats = report.get("stats", {})
    e2e = np.array([receiver.arrival[s] - sent_at[s] for s in received & expected]) * 1e3
    malformed_sent = inj["bytes"] + inj["truncated"] + inj["badargs"]
    crashes = int(bool(report.get("crashed"))) + int(crashed) + stats.get("errors", 0)
    lat = report.get("latency", {})
    summary = {
        "minutes": args.minutes, "rate_hz": args.rate, "delay": args.delay, "reorder": args.reorder,
        "model": Path(str(model)).name, "sent_seconds": round(sent_s, 1),
        "packets_sent": packets, "well_formed_frames": len(expected), "forwarded": len(received & expected),
        "missing": len(missing), "arrived_twice": len(twice), "unexpected": len(unexpected),
        "bad_roots": receiver.bad_roots, "injected": inj, "relay": stats, "crashes": crashes,
        "latency_ms": lat, "relay_cpu_s": report.get("cpu_s"),
        "end_to_end_ms": ({"p50": float(np.percentile(e2e, 50)), "p99": float(np.percentile(e2e, 99)),
                           "max": float(e2e.max())} if len(e2e) else {}),
    }
    nan = float("nan")
    e2e_ms = summary["end_to_end_ms"]
    cpu = report.get("cpu_s", nan)
    lines = [
        f"soak summary ({args.minutes:g} min, {sent_s:.0f} s of sending)",
        f"  packets sent         {packets} (frames, duplicate copies and junk)",
        f"  well-formed frames   {len(expected)}   forwarded {len(received & expected)}   missing {len(missing)}   "
        f"twice {len(twice)}   unexpected {len(unexpected)}   non-finite roots {receiver.bad_roots}",
        f"  injected             malformed {malformed_sent} (bytes {inj['bytes']}, truncated {inj['truncated']}, "
        f"bad args {inj['badargs']}) + NaN {inj['nan']}, dropped {inj['dropped']}, duplicates {inj['duplicates']}, "
        f"reordered {inj['reordered']}, unknown-bone frames {inj['unknown']}, gaps {inj['gaps']} "
        f"({inj['gap_frames']} frames), restarts {inj['restarts']}",
        f"  relay counted        malformed {stats.get('malformed')}, incomplete {stats.get('incomplete')}, nan "
        f"{stats.get('nan')}, duplicates {stats.get('duplicates')}, reordered {stats.get('reordered')}, late "
        f"{stats.get('late')}, missing upstream {stats.get('missing')}, gaps {stats.get('gaps')}, restarts "
        f"{stats.get('restarts')}, idle flushes {stats.get('idle_flushes')}, sessions {stats.get('sessions')}, "
        f"unknown bones {stats.get('unknown_bones')}, send errors {stats.get('send_errors')}",
        f"  crashes              {crashes} (relay internal errors {stats.get('errors')}, process died {crashed}, "
        f"serve thread crashed {report.get('crashed')})",
        f"  latency (relay)      receive -> forward, steady state: p50 {lat.get('latency_steady_p50_ms', nan):.2f} ms  "
        f"p99 {lat.get('latency_steady_p99_ms', nan):.2f} ms  max {lat.get('latency_steady_max_ms', nan):.2f} ms; "
        f"all frames incl. first-window batches: p99 {lat.get('latency_p99_ms', nan):.2f} ms  "
        f"max {lat.get('latency_max_ms', nan):.2f} ms",
        f"  hold (incl. delay)   p50 {lat.get('hold_p50_ms', nan):.0f} ms  p99 {lat.get('hold_p99_ms', nan):.0f} ms",
        f"  end to end           sender -> app: p50 {e2e_ms.get('p50', nan):.0f} ms  p99 {e2e_ms.get('p99', nan):.0f} ms"
        f"  max {e2e_ms.get('max', nan):.0f} ms",
        f"  relay CPU            {cpu:.0f} s ({100 * cpu / max(sent_s, 1e-9):.0f} % of one core)",
        f"  load average         {' '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} cores",
    ]
    print("\n" + "\n".join(lines), flush=True)
    if missing:
        print(f"MISSING well-formed frames (first 20): {missing[:20]}", flush=True)
    if report.get("traceback"):
        print(report["traceback"], file=sys.stderr)
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    tmp.cleanup()
    ok = not missing and not twice and not unexpected and not receiver.bad_roots and crashes == 0
    print("soak:", "PASS" if ok else "FAIL", flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
