"""Feet of the live relay (issue 13, item 6, live; docs/results.md "Feet in the live relay"): does
``stride relay``'s output slide the feet more than the suit's own root, and what does planting the
feet live (``--plant-feet``) change?

    python scripts/live_feet_eval.py NAME=INPUTS... [--model M] [--rate HZ] [--json OUT]

Each clip is sent as a pose-only VMC stream (:class:`stride.live.VMCReplayer`, root stripped, at
``--rate``; default the file's own rate) through :class:`stride.live.RelayCore` on a simulated clock,
once with the feet planted and once without, and the datagrams it forwards are read back by the
relay's own forward kinematics.  Per output, at the stream's rate:

* planted sliding of the foot joints (:func:`stride.evaluation.metrics.planted_sliding`, cm per
  1/100 s where a joint is within 3 cm of its lowest height; "Feet on suits"), and the same for the
  input with the file's own root (the suit's root);
* the support slip (as ``scripts/clean_feet_eval.py``): the pose-only foot lock of the input picks the
  supporting joint of every frame, and the slip is how far that joint moves horizontally in the
  output's world, % of the input's horizontal CM path;
* the end drift of the pelvis (% of the file root's path), the same with and without planting;
* the foot and knee joints' jerk (m/s³, pooled over the source's frames: mean and 99th percentile);
* the bones whose messages differ between the two outputs (only the legs' may), and whether every
  value read back is finite.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from stride import live
from stride import skeleton as sk
from stride.evaluation import metrics as M
from stride.features import load_clip
from stride.io import read_motion
from stride.live.vmc import parse_packet
from stride.nn.files import DEFAULT_MODEL
from stride.prediction.core import Runner, expand_inputs
from clean_feet_eval import FEET, KNEES, jerk, joint_slip, rounded, source_groups, support_of


def relay_stream(rep: live.VMCReplayer, runner: Runner, plant: bool) -> tuple[list[bytes], float]:
    """The datagrams the relay forwards for the whole clip of ``rep`` (simulated clock at its rate), and
    the seconds the relay took."""
    out: list[bytes] = []
    relay = live.RelayCore(runner, status_every=None, sink=out.append, plant_feet=plant)
    t0 = time.perf_counter()
    for i in range(rep.n_frames):
        relay.handle_packet(rep.bundle(i), recv=i / rep.rate)
    relay.flush()
    return out, time.perf_counter() - t0


def joints_of(datagrams: list[bytes]) -> np.ndarray:
    """``(F, 20, 3)`` canonical joints (cm) of forwarded frames, by the relay's forward kinematics."""
    frames = [parse_packet(d) for d in datagrams]
    return np.stack([live.forward_kinematics(v.rows, v.vals, v.root_pos, v.root_quat)[0] for v in frames if v])


def bones_changed(a: list[bytes], b: list[bytes]) -> set[str]:
    """Names of the bones whose messages differ between two outputs of the same stream."""
    names: set[str] = set()
    for x, y in zip(a, b):
        if x == y:
            continue
        px, py = parse_packet(x), parse_packet(y)
        for name, i in px.rows.items():
            if not np.array_equal(px.vals[i], py.vals[py.rows[name]]):
                names.add(name)
        if px.root_pos != py.root_pos or px.root_quat != py.root_quat:
            names.add("root")
    return names


def evaluate(path: Path, runner: Runner, rate: float | None) -> tuple[dict, dict]:
    """One clip's row and its jerk samples (``{"feet" | "knees": (root only, planted)}``)."""
    motion = read_motion(path)
    rate = float(rate or motion.fps)
    rep = live.VMCReplayer(motion, rate=rate, strip_root=True)
    ref = load_clip(motion, fps=rate)
    outs, secs = {}, {}
    for key, plant in (("root_only", False), ("planted", True)):
        outs[key], secs[key] = relay_stream(rep, runner, plant)
    joints = {k: joints_of(v) for k, v in outs.items()}
    n = min(len(ref.joints), *(len(j) for j in joints.values()))
    joints = {"suit": ref.joints[:n], **{k: j[:n] for k, j in joints.items()}}
    support = support_of(dataclasses.replace(ref, joints=ref.joints[:n]))
    path_cm = float(M.path_length(ref.com[:n])[-1])
    row = {"file": path.name, "path_cm": path_cm, "frames": n, "seconds": secs,
           "bones_changed": sorted(bones_changed(outs["root_only"], outs["planted"])),
           "finite": bool(all(np.isfinite(j).all() for j in joints.values()))}
    for key, j in joints.items():
        row[key] = {"planted_sliding": M.planted_sliding(j[:, FEET], rate),
                    "slip_pct": joint_slip(j, support, path_cm),
                    "end_drift_pct": M.end_drift(j[:, sk.PELVIS], ref.joints[:n, sk.PELVIS])[1]}
    jerks = {part: tuple(jerk(joints[k], idx, rate) for k in ("root_only", "planted"))
             for part, idx in (("feet", FEET), ("knees", KNEES))}
    return row, jerks


def source_summary(name: str, rows: list[dict], jerks: list[dict]) -> dict:
    """Means over a source's clips (slip and drift: clips >= 1 m) and its pooled jerk figures."""
    long = [r for r in rows if r["path_cm"] >= 100.0]
    out = {"source": name, "clips": len(rows), "clips_long": len(long)}
    for key in ("suit", "root_only", "planted"):
        out[f"sliding_{key}"] = float(np.nanmean([r[key]["planted_sliding"] for r in rows]))
        out[f"slip_{key}"] = float(np.median([r[key]["slip_pct"] for r in long])) if long else float("nan")
        out[f"drift_{key}"] = float(np.mean([r[key]["end_drift_pct"] for r in long])) if long else float("nan")
    for part in ("feet", "knees"):
        for k, label in ((0, "root_only"), (1, "planted")):
            x = np.concatenate([j[part][k] for j in jerks])
            out[f"{part}_jerk_mean_{label}"] = float(x.mean())
            out[f"{part}_jerk_p99_{label}"] = float(np.percentile(x, 99))
    out["bones_changed"] = sorted({b for r in rows for b in r["bones_changed"]})
    out["not_finite"] = [r["file"] for r in rows if not r["finite"]]
    out["seconds"] = {k: float(sum(r["seconds"][k] for r in rows)) for k in ("root_only", "planted")}
    return out


def summary_line(s: dict) -> str:
    """One source's summary in one line: suit's root | relay root only -> relay with the feet planted."""
    def trio(key, nd):
        return f"{s[key + '_suit']:.{nd}f} | {s[key + '_root_only']:.{nd}f} -> {s[key + '_planted']:.{nd}f}"

    def pair(key, nd):
        return f"{s[key + '_root_only']:.{nd}f} -> {s[key + '_planted']:.{nd}f}"
    return (f"{s['source']} ({s['clips']} clips, {s['clips_long']} >= 1 m): planted sliding {trio('sliding', 3)}; "
            f"support slip (median %) {trio('slip', 2)}; drift {pair('drift', 2)} %; foot jerk mean "
            f"{pair('feet_jerk_mean', 1)}, p99 {pair('feet_jerk_p99', 1)}; knee jerk mean {pair('knees_jerk_mean', 1)}, "
            f"p99 {pair('knees_jerk_p99', 1)}; bones changed {s['bones_changed'] or 'none'}; not finite "
            f"{s['not_finite'] or 'none'}; relay {s['seconds']['root_only']:.1f} -> {s['seconds']['planted']:.1f} s")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sources", nargs="+", help="NAME=FILE_OR_FOLDER (a name may repeat)")
    ap.add_argument("--model", default=DEFAULT_MODEL)
    ap.add_argument("--rate", type=float, help="frames per second sent (default: each file's own rate)")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    groups = source_groups(ap, args.sources)
    runner = Runner(args.model, threads=1)
    summaries, clips = [], {}
    for name, inputs in groups.items():
        rows, jerks = [], []
        for f in expand_inputs(inputs):
            row, j = evaluate(f, runner, args.rate)
            rows.append(row)
            jerks.append(j)
        summaries.append(source_summary(name, rows, jerks))
        clips[name] = [{k: r[k] for k in ("file", "path_cm", "suit", "root_only", "planted")} for r in rows]
        print(summary_line(summaries[-1]), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rounded({"sources": summaries, "clips": clips})))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
