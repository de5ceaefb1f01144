"""Long fuzzing campaigns of stride's readers of untrusted input (docs/results.md, "Robustness: fuzzing").

    python scripts/fuzz_campaign.py --target bvh --inputs 1000000 --seed 1 --crash-dir fuzz-crashes/bvh
    python scripts/fuzz_campaign.py --target vmc --inputs 1000000 --seed 1 --crash-dir fuzz-crashes/vmc
    python scripts/fuzz_campaign.py --target gltf --inputs 15000 --seed 1 --crash-dir fuzz-crashes/gltf

The mutators and properties are those of the bounded test in the suite (``tests/fuzzing.py``,
``tests/test_fuzz.py``):

* ``bvh``: a mutated small BVH file through ``read_bvh`` + ``global_positions``; the only
  allowed exception is ``BVHError`` naming the file, an accepted file must give finite positions;
* ``gltf``: a mutated ``.glb`` (bytes) or ``.gltf`` (fields) through ``read_gltf`` +
  ``global_positions``; as ``bvh``, with ``GLTFError`` (a ``BVHError``);
* ``vmc``: a mutated VMC packet (after 0-1 clean frames) through ``VMCRelay.handle_packet`` on
  an injected clock, no network; nothing may reach the relay's safety net (``errors``), no
  non-finite root may be forwarded.

Input ``i`` of seed ``s`` depends only on ``(s, i)`` (VMC: and the inputs before it in its chunk of
100, replayed), so results do not depend on ``--workers`` and one input is reproduced with
``--start i --inputs 1``.  Every failure is counted by exception type and place; the input of the
first ones of each kind is saved to ``--crash-dir`` (``.bin``: the file or packet, ``.txt``: the
traceback and the command that reproduces it).  Exit status 1 if anything failed.  ``kill -TERM``
(or Ctrl-C) stops a campaign and prints the summary of the inputs done so far.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import fuzzing  # noqa: E402  (tests/fuzzing.py: the mutators shared with the test suite)

BLOCK = 5000
"""Inputs per unit of work (a multiple of the VMC chunk, so that blocks never split a chunk)."""
SAVE_PER_KIND = 5
"""Inputs saved per distinct failure (exception type and place)."""
HANG_S = 30.0
"""Per-input time limit: a longer input is a failure (FuzzTimeout), not a stalled campaign."""

_state: dict = {}


def _init(target: str, tmp_dir: str | None) -> None:
    """Per process: the seeds (BVH) or the relay harness (VMC), a scratch file (or folder: glTF)."""
    _state["target"] = target
    if target == "bvh":
        _state["seeds"] = fuzzing.bvh_seeds()
        _state["path"] = Path(tempfile.mkdtemp(prefix="stride-fuzz-", dir=tmp_dir)) / "input.bvh"
    elif target == "gltf":
        _state["path"] = Path(tempfile.mkdtemp(prefix="stride-fuzz-", dir=tmp_dir))
    else:
        _state["harness"] = fuzzing.VMCHarness()


def _kind(e: BaseException) -> str:
    """Exception type and the innermost stride (else innermost) frame it came from; for a broken
    property without an exception (:class:`fuzzing.FuzzFailure`), which property."""
    if isinstance(e, fuzzing.FuzzFailure):
        return f"FuzzFailure: {e.kind}"
    tb = traceback.extract_tb(e.__traceback__)
    ours = [f for f in tb if "/stride/" in f.filename.replace(os.sep, "/")] or tb
    where = f" at {Path(ours[-1].filename).name}:{ours[-1].lineno}" if ours else ""
    return f"{type(e).__name__}{where}"


def _block(args: tuple[int, int, int]) -> dict:
    """Run inputs ``start .. start + count - 1``; returns counts and failure records."""
    seed, start, count = args
    failures = []

    def on_failure(i: int, data: bytes, e: BaseException) -> None:
        failures.append({"index": i, "kind": _kind(e), "message": f"{type(e).__name__}: {str(e)[:500]}",
                         "traceback": "".join(traceback.format_exception(type(e), e, e.__traceback__)),
                         "data": data})

    t0 = time.perf_counter()
    if _state["target"] == "bvh":
        counts = fuzzing.run_bvh(seed, start, count, _state["path"], _state["seeds"], timeout=HANG_S,
                                 on_failure=on_failure)
    elif _state["target"] == "gltf":
        counts = fuzzing.run_gltf(seed, start, count, _state["path"], timeout=HANG_S, on_failure=on_failure)
    else:
        h = _state["harness"]
        h.forwarded = 0
        counts = fuzzing.run_vmc(h, seed, start, count, timeout=HANG_S, on_failure=on_failure)
    return {"start": start, "count": count, "counts": counts, "failures": failures,
            "seconds": time.perf_counter() - t0}


def _save(crash_dir: Path, target: str, seed: int, f: dict) -> Path:
    crash_dir.mkdir(parents=True, exist_ok=True)
    stem = crash_dir / f"{target}-seed{seed}-input{f['index']}"
    stem.with_suffix(".bin").write_bytes(f["data"])
    cmd = (f"python scripts/fuzz_campaign.py --target {target} --seed {seed} --start {f['index']} --inputs 1")
    stem.with_suffix(".txt").write_text(f"{f['kind']}\n{f['message']}\n\nreproduce: {cmd}\n\n{f['traceback']}")
    return stem.with_suffix(".bin")


def _duration(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m{s % 60:02d}s" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--target", choices=("bvh", "gltf", "vmc"), required=True)
    ap.add_argument("--inputs", type=int, default=1_000_000, help="number of inputs (default 1,000,000)")
    ap.add_argument("--start", type=int, default=0, help="index of the first input (default 0)")
    ap.add_argument("--seed", type=int, default=1, help="campaign seed (the test suite uses 0)")
    ap.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    ap.add_argument("--crash-dir", type=Path, default=Path("fuzz-crashes"),
                    help="where failing inputs are saved (default fuzz-crashes/)")
    ap.add_argument("--tmp-dir", default=None, help="scratch folder for BVH inputs (default: the system's)")
    ap.add_argument("--json", type=Path, default=None, help="also write the summary as JSON here")
    ap.add_argument("--block", type=int, default=BLOCK, help=f"inputs per work unit (default {BLOCK})")
    args = ap.parse_args(argv)
    if args.inputs < 1 or args.workers < 1 or args.block < 1 or args.start < 0:
        ap.error("--inputs, --workers and --block must be >= 1, --start >= 0")

    end = args.start + args.inputs
    blocks = [(args.seed, s, min(args.block, end - s)) for s in range(args.start, end, args.block)]
    print(f"fuzz {args.target}: inputs {args.start:,}..{end - 1:,} seed {args.seed} workers {args.workers} "
          f"({os.cpu_count()} CPUs, {platform.python_implementation()} {platform.python_version()})", flush=True)
    totals: dict[str, int] = {}
    kinds: dict[str, dict] = {}
    saved: list[str] = []
    done = 0
    t0 = time.perf_counter()
    interrupted = False

    def take(r: dict) -> None:
        nonlocal done
        done += r["count"]
        for k, v in r["counts"].items():
            totals[k] = totals.get(k, 0) + v
        for f in r["failures"]:
            k = kinds.setdefault(f["kind"], {"count": 0, "first_index": f["index"], "message": f["message"]})
            k["count"] += 1
            k["first_index"] = min(k["first_index"], f["index"])
            if k["count"] <= SAVE_PER_KIND:
                saved.append(str(_save(args.crash_dir, args.target, args.seed, f)))
        dt = time.perf_counter() - t0
        rate = done / dt if dt > 0 else 0.0
        eta = (args.inputs - done) / rate if rate > 0 else 0.0
        print(f"  {done:>10,} / {args.inputs:,} ({100 * done / args.inputs:5.1f} %)  {rate:7.0f} inputs/s  "
              f"failures {totals.get('failures', 0)}  elapsed {_duration(dt)}  eta {_duration(eta)}", flush=True)

    def terminate(signum, frame):  # kill -TERM (or Ctrl-C): stop, summarise what was done
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, terminate)
    signal.signal(signal.SIGINT, terminate)  # also when started in the background (SIGINT ignored)
    try:
        if args.workers == 1:
            _init(args.target, args.tmp_dir)
            for b in blocks:
                take(_block(b))
        else:
            with mp.get_context("spawn").Pool(args.workers, _init, (args.target, args.tmp_dir)) as pool:
                for r in pool.imap_unordered(_block, blocks):
                    take(r)
    except KeyboardInterrupt:
        interrupted = True
        print("interrupted: summary of the inputs done so far", flush=True)

    seconds = time.perf_counter() - t0
    failures = totals.get("failures", 0)
    summary = {
        "target": args.target, "seed": args.seed, "start": args.start, "inputs": done,
        "requested": args.inputs, "interrupted": interrupted, "workers": args.workers,
        "cpus": os.cpu_count(), "seconds": round(seconds, 1), "inputs_per_s": round(done / max(seconds, 1e-9), 1),
        "failures": failures, "exception_types": kinds, "saved": saved,
        "outcomes": {k: v for k, v in sorted(totals.items()) if k != "failures"},
    }
    print(f"\nsummary ({args.target}, seed {args.seed}):")
    print(f"  inputs        {done:,}{' (interrupted)' if interrupted else ''}")
    print(f"  duration      {_duration(seconds)} ({summary['inputs_per_s']:,.0f} inputs/s, {args.workers} worker(s))")
    print(f"  outcomes      " + ", ".join(f"{k} {v:,}" for k, v in summary["outcomes"].items() if v))
    print(f"  failures      {failures:,} ({len(kinds)} distinct exception type(s))")
    for kind, k in sorted(kinds.items(), key=lambda kv: -kv[1]["count"]):
        print(f"    {k['count']:>8,}  {kind}  (first: input {k['first_index']}) {k['message'][:160]}")
    if saved:
        print(f"  saved         {len(saved)} input(s) under {args.crash_dir}/")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=1) + "\n")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
