"""``stride evaluate``: every method on the same clips with the metrics of peers.md.

Methods: ``unet`` (the shipped Bandai-only u-net, or ``--model``), ``cnn`` (the paper's CNN
baseline), ``unet-rwi`` (u-net trained on run/walk/idle only), ``foot-locking`` (what IMU suits do
live) and ``fusion`` (the velocity of the default network, ``unet-sources``, or ``--model``,
calibrated by and blended with the planted feet, :mod:`stride.prediction.fusion`).  Inputs are BVH
clips that carry a real global root (the reference); every method sees only their pose.  Metric
definitions: :mod:`stride.evaluation.metrics`.
"""
from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from stride.evaluation import metrics as M
from stride.nn.dataset import labels_from_name, split_clips
from stride.features import DEFAULT_FPS, load_clip, trim_jumps
from stride.io import read_motion
from stride.skeleton import FEET

from stride.prediction.core import METHODS



def parse_methods(spec) -> tuple[list[str], dict[str, tuple[str, str | None]]]:
    """Method list of ``--methods``: ``(labels, {label: (method, model)})``.

    Each entry is a method name (:data:`~stride.prediction.core.METHODS`), or ``LABEL=CHECKPOINT``
    (the u-net method with that checkpoint, reported as LABEL: an ablation, a candidate model),
    or ``LABEL=METHOD:CHECKPOINT`` (e.g. ``new-fusion=fusion:runs/x/best.pt``).
    """
    items = [m.strip() for m in (spec.split(",") if isinstance(spec, str) else spec) if m.strip()]
    labels, table = [], {}
    for item in items:
        label, _, model = item.partition("=")
        method = label
        if model:
            head, sep, rest = model.partition(":")
            method, model = (head, rest) if sep and head in METHODS else ("unet", model)
        if method not in METHODS:
            raise ValueError(f"unknown method {label!r} in --methods; choose from {', '.join(METHODS)} "
                             "or give LABEL=CHECKPOINT")
        if label in table:
            raise ValueError(f"--methods names {label!r} twice")
        labels.append(label)
        table[label] = (method, model or None)
    return labels, table


def method_trajectory(clip, method: str, model=None, step: int = 1, memo: dict | None = None):
    """Predicted ``(joints (F, 20, 3), cm (F, 3))`` of a canonical clip by one method, in cm.

    The prediction starts where the reference starts (peers.md: aligned at the first frame).
    ``memo`` (a dict kept for one clip) shares a network's trajectory between the methods that
    run the same checkpoint (the u-net alone and the fusion), so it is computed once.
    """
    from stride.prediction.fusion import fuse
    from stride.prediction.core import method_model, predict_clip, predict_method, shared_runner

    key = method_model(method, model)
    if key is None:  # foot locking: no network
        traj = predict_method(clip, method, step=step)
    else:
        memo = {} if memo is None else memo
        if str(key) not in memo:
            memo[str(key)] = predict_clip(clip, shared_runner(str(key)), step=step)
        traj = fuse(memo[str(key)]) if method == "fusion" else memo[str(key)]
    return traj.joints, traj.com


def rig_label(motion, clip) -> str:
    """A name for the rig a clip uses: its joint count and the names of its root and left-hip
    joints (clips with the same label share a skeleton layout)."""
    names = motion.joint_names
    hip = clip.mapping.joints.get("left_hip", -1) if clip.mapping is not None else -1
    return f"{len(names)} joints, root {names[0]}, hip {names[hip] if hip >= 0 else '?'}"


def _evaluate_file(job) -> dict:
    path, methods, models, step = job
    try:
        motion = read_motion(path)
        full = load_clip(motion, fps=DEFAULT_FPS)
    except Exception as e:
        return {"file": str(path), "error": f"{type(e).__name__}: {e}"}
    clip, kept = trim_jumps(full)  # a reference root that jumps (a bind pose elsewhere): scored after it
    ref_j, ref_com = clip.joints, clip.com
    out = {"file": Path(path).name, "path": str(path), "content": labels_from_name(Path(path).name)[0],
           **({"kept_frames": list(kept)} if kept != (0, full.n_frames) else {}),
           "rig": rig_label(motion, clip),
           # the file's own root, scored like a prediction (for a suit whose root is an estimate)
           "reference_foot_sliding": M.foot_sliding(clip.joints[:, list(FEET)], clip.joints[:, list(FEET)], clip.fps),
           "path_cm": float(M.path_length(ref_com)[-1]), "frames": clip.n_frames, "methods": {},
           "reference_com": ref_com, "heading": clip.heading, "pred_com": {}}
    memo: dict = {}
    for method in methods:
        base, model = models.get(method, (method, None))
        try:
            pj, pc = method_trajectory(clip, base, model, step, memo)
        except Exception as e:
            out["methods"][method] = {"error": f"{type(e).__name__}: {e}"}
            continue
        r = M.evaluate_clip(pj, ref_j, pc, ref_com, fps=clip.fps)
        pred = M.align_start(pc, ref_com)
        r["max_excursion_cm"] = float(np.linalg.norm((pred - pred[:1])[:, [0, 2]], axis=1).max())
        out["pred_com"][method] = pred
        out["methods"][method] = r
    return out


def evaluate_files(inputs: list[str], methods=("fusion", "unet", "cnn", "foot-locking"), models: dict | None = None,
                   step: int = 1, workers: int | None = None, split: tuple[str, str] | None = None,
                   progress: bool = True) -> list[dict]:
    """Evaluate methods on BVH clips; returns one record per clip (see :func:`_evaluate_file`).

    ``methods``: labels (see :func:`parse_methods`); ``models``: ``{label: checkpoint}`` or
    ``{label: (method, checkpoint)}`` for labels that are not plain method names.
    ``split``: ``(manifest.json, "test")`` keeps only the files the manifest puts in that split.
    """
    from tqdm import tqdm

    from stride.prediction.core import expand_inputs

    files = expand_inputs(list(inputs))
    if split:
        keep = {c["name"] for c in split_clips(split[0], split[1])}
        files = [f for f in files if f.name in keep]
        if not files:
            raise FileNotFoundError(f"none of the inputs is in the {split[1]!r} split of {split[0]}")
    table = {}
    for m in methods:
        given = (models or {}).get(m)
        base, model = given if isinstance(given, tuple) else (m, given)
        if base not in METHODS:
            raise ValueError(f"unknown method {m!r}; choose from {', '.join(METHODS)} (or give it a checkpoint)")
        table[m] = (base, model)
    jobs = [(f, tuple(methods), table, step) for f in files]
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    import multiprocessing

    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:  # torch-safe
        return list(tqdm(ex.map(_evaluate_file, jobs, chunksize=4), total=len(jobs), desc="evaluate",
                         unit="clip", disable=not progress))


STATIONARY = {"bow", "bye", "byebye", "respond", "call", "guide", "wave-both-hands", "wave-left-hand",
              "wave-right-hand", "raise-up-both-hands", "raise-up-left-hand", "raise-up-right-hand"}


def summarise_records(records: list[dict], methods) -> dict:
    """Per method: metrics.summarise overall and per content label, plus per-clip rows."""
    good = [r for r in records if "error" not in r]
    out = {"clips": len(good), "failed": [r for r in records if "error" in r], "methods": {}}
    for m in methods:
        rows = [(r, r["methods"][m]) for r in good if "error" not in r["methods"].get(m, {"error": 1})]
        s = M.summarise([x for _, x in rows], [r["content"] for r, _ in rows])
        idle = [x["max_excursion_cm"] for r, x in rows if r["content"] in STATIONARY]
        s["stationary_max_excursion_cm"] = float(np.mean(idle)) if idle else None
        s["per_clip"] = [{"file": r["file"], "content": r["content"], "path_cm": round(r["path_cm"], 1),
                          "end_drift_cm": round(x["end_drift_cm"], 2), "end_drift_pct": round(x["end_drift_pct"], 2),
                          "foot_sliding": x.get("foot_sliding"), "reference_foot_sliding": r.get("reference_foot_sliding"),
                          "cum_err_5m": x.get("cum_err_5m"), "max_excursion_cm": round(x["max_excursion_cm"], 2)}
                         for r, x in rows]
        out["methods"][m] = s
    return out


LONG_PATH_CM = 100.0  # the across-rigs comparison counts clips that travel at least 1 m


def across_rigs_section(records: list[dict], methods) -> list[str]:
    """Markdown lines: per rig (:func:`rig_label`), the mean end-of-clip drift (% of path) of each
    method over all its clips and over those that travel ≥ 1 m, and on how many of those the first
    method drifts less than foot locking."""
    rigs = sorted({r.get("rig", "?") for r in records})
    lock = "foot-locking" if "foot-locking" in methods else None
    head = ["rig", "clips", "≥ 1 m"] + [f"{m} % (all / ≥ 1 m)" for m in methods]
    if lock and methods[0] != lock:
        head.append(f"{methods[0]} below {lock} (≥ 1 m)")
    lines = ["", "## Across rigs (end-of-clip drift, % of path; per-clip means)", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for rig in rigs:
        rows = [r for r in records if r.get("rig", "?") == rig]
        long = [r for r in rows if r["path_cm"] >= LONG_PATH_CM]
        drift = lambda rs, m: [r["methods"][m]["end_drift_pct"] for r in rs  # noqa: E731
                               if "end_drift_pct" in r["methods"].get(m, {})]
        cells = [rig, str(len(rows)), str(len(long))]
        for m in methods:
            a, b = drift(rows, m), drift(long, m)
            cells.append(f"{_fmt(float(np.mean(a)) if a else None, 1)} / {_fmt(float(np.mean(b)) if b else None, 1)}")
        if lock and methods[0] != lock:
            wins = sum(r["methods"][methods[0]].get("end_drift_pct", np.inf) < r["methods"][lock].get("end_drift_pct", np.inf)
                       for r in long)
            cells.append(f"{wins} of {len(long)}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _fmt(v, nd=2) -> str:
    return "–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{nd}f}"


def _table1_lines(summary: dict, methods) -> list[str]:
    """The report's Table 1: per-frame errors, frames pooled over clips."""
    lines = ["## Table 1 (per-frame errors, frames pooled over clips; 100 Hz)", "",
             "| method | μ_f | μ_l | μ_v | σ_f | σ_l | σ_v |", "|---|---|---|---|---|---|---|"]
    for m in methods:
        t = summary["methods"][m]["overall"]["table1_pooled_frames"]
        lines.append(f"| {m} | " + " | ".join(_fmt(t.get(k), 3) for k in
                                               ("mu_f", "mu_l", "mu_v", "sigma_f", "sigma_l", "sigma_v")) + " |")
    return lines + ["", "forward/lateral in cm/frame, vertical (absolute height) in cm.", ""]


def _drift_lines(summary: dict, methods) -> list[str]:
    """The drift table: per-clip means of the cumulative, timed and end errors, sliding and jitter."""
    lines = ["## Drift (per-clip means)", "",
             "| method | cum. err 1 m | 2 m | 5 m | 7 m | err 2 s | 5 s | 10 s | end drift cm | end drift % | "
             "foot sliding | jitter m/s³ | idle excursion cm |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for m in methods:
        s = summary["methods"][m]
        c = s["overall"]["clip_mean"]
        lines.append(f"| {m} | " + " | ".join(_fmt(c.get(k), 1) for k in (
            "cum_err_1m", "cum_err_2m", "cum_err_5m", "cum_err_7m", "disp_err_2s", "disp_err_5s", "disp_err_10s",
            "end_drift_cm", "end_drift_pct")) + f" | {_fmt(c.get('foot_sliding'), 3)} | {_fmt(c.get('jitter'), 0)}"
            f" | {_fmt(s['stationary_max_excursion_cm'], 1)} |")
    return lines + ["", "Cumulative error in cm after travelling d (TransPose protocol); error after t s in cm (3D, "
                    "TIP protocol); foot sliding in cm per 1/100 s on reference-planted frames; idle excursion: mean "
                    "over stationary clips of the largest horizontal distance of the predicted CM from its start.", ""]


def _class_lines(summary: dict, good: list[dict], methods) -> list[str]:
    """Cumulative error at 5 m and end drift per motion class (the file names' content labels)."""
    lines = ["## By motion class (per-clip means)", "", "| class | clips | " + " | ".join(
        f"{m} 5 m | {m} drift %" for m in methods) + " |", "|---|---|" + "---|---|" * len(methods)]
    for cls in sorted({r["content"] for r in good}):
        row = [cls, str(sum(r["content"] == cls for r in good))]
        for m in methods:
            c = summary["methods"][m]["by_class"].get(cls, {}).get("clip_mean", {})
            row += [_fmt(c.get("cum_err_5m"), 1), _fmt(c.get("end_drift_pct"), 1)]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _per_clip_lines(summary: dict, good: list[dict], methods) -> list[str]:
    """Each clip's path and end drift per method, then the clips that failed and why."""
    lines = ["", "## Per clip: end-of-clip drift (% of path)", "",
             "| clip | path m | " + " | ".join(methods) + " |", "|---|---|" + "---|" * len(methods)]
    for r in good:
        lines.append(f"| {r['file']} | {r['path_cm'] / 100:.2f} | " + " | ".join(
            _fmt(r["methods"][m].get("end_drift_pct"), 1) for m in methods) + " |")
    if summary["failed"]:
        lines += ["", "## Failed clips", ""] + [f"- {r['file']}: {r['error']}" for r in summary["failed"]]
    return lines


def _figure_lines(summary: dict, good: list[dict], methods, report: Path, figure_clips: int) -> list[str]:
    """Write the error-density, cumulative-error and trajectory figures into ``report``; their lines."""
    from stride.evaluation.plots import cumulative_error_figure, error_density_figure, trajectory_figure

    error_density_figure(report / "error_density.png",
                         {m: [r["methods"][m]["per_frame"] for r in good if r["methods"][m].get("per_frame")]
                          for m in methods})
    cumulative_error_figure(report / "cumulative_error.png", {m: summary["methods"][m]["overall"]["clip_mean"]
                                                              for m in methods})
    lines = ["", "## Figures", "", "![error densities](error_density.png)", "",
             "![cumulative error](cumulative_error.png)", ""]
    chosen = sorted(good, key=lambda r: -r["path_cm"])[: figure_clips // 2]  # the longest paths,
    chosen += [r for r in good if r["content"] in STATIONARY][:1]  # one clip standing, one running
    chosen += [r for r in good if r["content"] in ("run", "dash")][:1]
    for rec in {id(r): r for r in chosen}.values():  # each clip once
        name = Path(rec["file"]).stem + ".png"
        trajectory_figure(report / name, DEFAULT_FPS, rec["heading"], rec["pred_com"],
                          reference=rec["reference_com"], title=rec["file"])
        lines += [f"![{rec['file']}]({name})", ""]
    return lines


def write_report(records: list[dict], methods, report: str | os.PathLike, title: str = "stride evaluation",
                 command: str = "", figure_clips: int = 4, viewers: bool = True) -> dict:
    """Write ``report.md``, ``metrics.json`` and figures into ``report``; returns the summary.
    ``viewers``: also one ``stride view`` page per clip in ``report/viewer/`` (linked from report.md)."""
    report = Path(report)
    report.mkdir(parents=True, exist_ok=True)
    summary = summarise_records(records, methods)
    summary["command"] = command
    (report / "metrics.json").write_text(json.dumps(summary, indent=1, default=float))
    good = [r for r in records if "error" not in r]
    lines = [f"# {title}", "", f"{summary['clips']} clips; regenerate with:", "", "```", command, "```", ""]
    lines += _table1_lines(summary, methods) + _drift_lines(summary, methods) + _class_lines(summary, good, methods)
    lines += across_rigs_section(good, methods) + _per_clip_lines(summary, good, methods)
    lines += _figure_lines(summary, good, methods, report, figure_clips)
    if viewers:
        from stride.viewer import report_pages

        lines += report_pages(good, methods, report)
    (report / "report.md").write_text("\n".join(lines) + "\n")
    return summary


def cleanup_section(records: list[dict], model: str, report, workers: int | None = None) -> dict:
    """Foot clean-up and flight-phase rows (:mod:`stride.evaluation.feet`) for the evaluated clips,
    appended to ``report/report.md`` and ``metrics.json`` (key ``cleanup``)."""
    import multiprocessing

    from stride.evaluation import feet as C

    good = [r for r in records if "error" not in r]
    jobs = [(r["path"], model, 1, r["content"] in ("run", "dash"), True) for r in good]
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs) or 1))
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:
        rows = list(ex.map(C.evaluate, jobs, chunksize=4))
    s = C.summarise([r for r in rows if "error" not in r])
    report = Path(report)
    with open(report / "report.md", "a") as f:
        f.write("\n" + C.report(s, f"Foot clean-up and flight phases ({model})") + "\n")
    metrics = json.loads((report / "metrics.json").read_text())
    metrics["cleanup"] = s
    (report / "metrics.json").write_text(json.dumps(metrics, indent=1, default=float))
    return s


def register_cli(sub) -> None:
    p = sub.add_parser("evaluate", help="compare methods on clips that have a real global root")
    p.add_argument("inputs", nargs="+", help="BVH, FBX or glTF files, folders or globs (with a real global root)")
    p.add_argument("--methods", default="fusion,unet,cnn,foot-locking,lowest-joint",
                   help=f"comma-separated, from {','.join(METHODS)}; LABEL=CHECKPOINT adds a u-net checkpoint, "
                        "LABEL=METHOD:CHECKPOINT a method run with that checkpoint")
    p.add_argument("--model", help="checkpoint for the 'unet' and 'fusion' methods (default: the method's own, "
                   "unet for 'unet', unet-sources for 'fusion')")
    p.add_argument("--report", required=True, help="folder for report.md, metrics.json and figures")
    p.add_argument("--manifest", help="cache manifest.json: evaluate only the clips of --split")
    p.add_argument("--split", default="test", choices=["train", "val", "test"])
    p.add_argument("--step", type=int, default=1, help="window step for the learned methods")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--title", default="stride evaluation")
    p.add_argument("--json", action="store_true", help="also print metrics.json to stdout")
    p.add_argument("--cleanup", action="store_true",
                   help="add foot clean-up (sliding, penetration) and flight-phase (run/dash airborne height) rows")
    p.add_argument("--no-viewers", dest="viewers", action="store_false",
                   help="no `stride view` page per clip in REPORT/viewer/ (default: one per clip, linked from report.md)")

    def run(args) -> int:
        import shlex
        import sys

        methods, table = parse_methods(args.methods)
        if args.model:
            table = {k: (m, args.model if m in ("unet", "fusion") and k == m else model)
                     for k, (m, model) in table.items()}
        records = evaluate_files(args.inputs, methods, table, args.step,
                                 args.workers, (args.manifest, args.split) if args.manifest else None)
        command = "stride " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else ""
        s = write_report(records, methods, args.report, args.title, command, viewers=args.viewers)
        if args.cleanup:
            s["cleanup"] = cleanup_section(records, args.model or "unet", args.report, args.workers)
        if args.json:
            print(json.dumps(s, default=float))
        print((Path(args.report) / "report.md").read_text())
        return 0

    p.set_defaults(func=run)
