"""Replay the fusion on stored network runs: a fusion setting measured across sources in seconds,
without running the networks again (``scripts/loso_eval.py`` runs them and 96 settings each time).

    python scripts/fusion_replay.py build SOURCE MODEL INPUTS... --out RUN.pkl [--manifest M --split test]
    python scripts/fusion_replay.py run RUN.pkl... [--set KEY=VALUE ...]
    python scripts/fusion_replay.py live RUN.pkl... [--delay D ...] [--set KEY=VALUE ...] [--takes [NAME,...]]
    python scripts/fusion_replay.py refresh RUN.pkl... --metrics METRICS.json...
    python scripts/fusion_replay.py bars RUN.pkl... [--kinds]

``build`` predicts every clip once (window step 1, as ``loso_eval``: the same clips, the same
network output) and pickles the clips, the network trajectories and the baselines' metrics (a
working file, not for the repository: it holds the clips). ``run`` fuses every clip with
:func:`stride.prediction.fusion.fuse`'s defaults and with them changed by ``--set`` (values: a
number, ``a,b`` for a pair, ``none``, ``true``/``false`` or a word, e.g. ``--set
stance_handover=0.2,0.6 --set still_point=network``) and prints, per run and for both: the mean end
drift (% of path) over the clips ≥ 1 m, the clips more than 1 point beyond lowest-joint locking,
the short clips ending more than 5 cm off, and the mean cumulative error at 5 m (a run of the Bandai
test split); first, the network's own mean end drift and clips beyond lowest-joint + 1 point. The
default's figures are those of ``scripts/loso_table.py`` on the same runs.

``live`` streams every stored clip frame by frame through
:class:`stride.prediction.streaming.StreamingPredictor` (the default method live, with the run's own
network and its ``fusion_settings`` from ``--set``) at each delay D and prints the same figures,
after the offline default's: how the live fusion does on sources its network never saw.  With
``--takes``, for clips that are consecutive pieces of longer takes (names ending ``_NNN``, as
``scripts/cut_pieces.py`` writes them), each take is one stream, its pieces pushed back to back and
scored piece by piece: a relay left running through a take (``--takes A,B``: only those takes).

``bars`` prints, per source (runs of the same source pooled: a large source built in parts), the
default's mean end drift over the clips ≥ 1 m with its 95 % bootstrap interval (as
``loso_table.intervals``), the network alone, ``foot-locking`` and lowest-joint locking beside it,
and issue 13's per-clip bars: the clips beyond lowest-joint + 1 point, beyond the better of the
network and ``foot-locking`` + 1 point, and the short clips more than 5 cm off; with ``--kinds``,
the same over the clips ≥ 1 m of each kind of motion where the names say it
(``loso_table.kind_of``).

``refresh`` brings ``scripts/loso_eval.py``'s per-clip metrics up to date with today's code after a
change to the fusion or a lock, without running the networks again: a clip whose default fusion or
``foot-locking`` no longer gives its stored end drift (to 1e-3 cm) gets every method recomputed from
the stored run of its source (matched by file name); the others are left as they are.
"""
from __future__ import annotations

import argparse
import json
import math
import pickle
import re
import sys
from pathlib import Path

import numpy as np

from loso_eval import eval_clip, kept_metrics, method_tracks, select_files
import loso_table as L
from stride.evaluation import metrics as M
from stride.prediction.core import Runner, Trajectory, predict_clip, predict_method
from stride.prediction.fusion import FUSE_DEFAULTS, fuse
from stride.prediction.streaming import DEFAULT_DELAY, STREAM_DECIDED, StreamingPredictor


def build(source: str, model: str, inputs: list[str], out: Path, manifest: str | None, split: str) -> None:
    runner = Runner(model, threads=1)
    rows = []
    for f in select_files(inputs, manifest, split):
        try:
            clip, _, _ = eval_clip(f)
            traj = predict_clip(clip, runner, step=1)
            lj = kept_metrics(predict_method(clip, "lowest-joint", step=1), clip)
        except Exception as e:  # noqa: BLE001 - listed and left out, as loso_eval.py does
            print(f"{f}: {e}", file=sys.stderr)
            continue
        rows.append({"file": f.name, "traj": traj, "path_cm": float(M.path_length(clip.com)[-1]), "lowest-joint": lj})
    stored = str(Path(model).resolve()) if Path(model).is_file() else model  # `live` may run from elsewhere
    out.write_bytes(pickle.dumps({"source": source, "model": stored, "clips": rows}))
    print(f"{source}: {len(rows)} clips -> {out}")


def parse_value(text: str):
    """A ``--set`` value: ``none``, ``true``/``false``, a number, ``a,b`` (a pair of numbers) or a word."""
    low = text.lower()
    if low in ("none", "true", "false"):
        return {"none": None, "true": True, "false": False}[low]
    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        return text
    return tuple(parts) if len(parts) > 1 else parts[0]


def parse_settings(items: list[str], reserved: tuple[str, ...] = ()) -> dict:
    """``--set KEY=VALUE`` items as ``fuse()`` keyword arguments (values by :func:`parse_value`); a
    ValueError names an item that is not ``KEY=VALUE`` with KEY a setting of ``fuse()`` outside
    ``reserved``, and lists the settings there are."""
    settings = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in FUSE_DEFAULTS or key in reserved:
            valid = ", ".join(sorted(k for k in FUSE_DEFAULTS if k not in reserved))
            raise ValueError(f"--set {item!r}: expected KEY=VALUE, e.g. stance_handover=0.2,0.6, with KEY one of {valid}")
        settings[key] = parse_value(value)
    return settings


def metric_rows(run: dict, label: str, method) -> list[dict]:
    """``loso_table``'s rows of one stored run: per clip its path and the metrics of lowest-joint
    locking and, under ``label``, of ``method(traj)`` on the stored network trajectory."""
    return [{"path_cm": r["path_cm"], "methods": {"lowest-joint": r["lowest-joint"],
                                                  label: kept_metrics(method(r["traj"]), r["traj"].clip)}}
            for r in run["clips"]]


def score(run: dict, settings: dict) -> dict:
    """The figures of one fusion setting on one stored run, by ``loso_table``'s rules."""
    return summary(metric_rows(run, "fused", lambda traj: fuse(traj, **settings)))


def live_com(runner, clip, delay: int, settings: dict, method: str | None = None, **predictor) -> np.ndarray:
    """``(F, 3)`` CM of ``clip`` streamed frame by frame at ``delay`` through
    :class:`stride.prediction.streaming.StreamingPredictor` (``method``: its default when ``None``;
    ``predictor``: its other arguments, e.g. ``height_sigma``) with the live fusion's ``settings``
    (``fusion_settings``), from the reference's first CM."""
    sp = StreamingPredictor(runner, delay=delay, method=method, start=clip.com[0], fusion_settings=settings,
                            **predictor)
    est = sp.push_all(clip.joints, clip.lumbar)
    return np.array([e.com for e in est])


def com_track(clip, com: np.ndarray, method: str = "live") -> Trajectory:
    """A trajectory of ``clip`` with CM ``com`` ``(F, 3)`` (its pelvis from the pose's CM offset), to score."""
    return Trajectory(com=com, pelvis=com - clip.com_offset, uncertainty=np.zeros_like(com), fps=clip.fps,
                      clip=clip, method=method)


def streamed(traj, runner: Runner, delay: int, settings: dict):
    """The trajectory of ``traj``'s clip streamed through the live fusion (:func:`live_com`)."""
    return com_track(traj.clip, live_com(runner, traj.clip, delay, settings, method="fusion"))


def live_score(run: dict, runner: Runner, delay: int, settings: dict) -> dict:
    """:func:`score`'s figures of the live fusion at ``delay`` on one stored run, with its network ``runner``."""
    return summary(metric_rows(run, "fused", lambda traj: streamed(traj, runner, delay, settings)))


def take_of(name: str) -> str:
    """The take a piece ``NAME_NNN.bvh`` was cut from (its name without the piece number)."""
    return re.sub(r"_\d+$", "", Path(name).stem)


def run_takes(run: dict, takes: list[str] | None) -> dict[str, list[dict]]:
    """The pieces of each take of ``run`` (only ``takes``, if given), in name order; a ValueError
    names a take of ``takes`` that the run does not have."""
    groups: dict[str, list[dict]] = {}
    for r in sorted(run["clips"], key=lambda r: r["file"]):
        groups.setdefault(take_of(r["file"]), []).append(r)
    if takes is None:
        return groups
    if missing := sorted(set(takes) - set(groups)):
        raise ValueError(f"--takes: {', '.join(missing)} not in the run of {run['source']}; its takes: "
                         f"{', '.join(sorted(groups))}")
    return {t: rows for t, rows in groups.items() if t in takes}


def take_streams(run: dict, runner: Runner, delay: int, settings: dict,
                 takes: list[str] | None) -> tuple[dict, dict]:
    """``run`` with only the pieces of ``takes`` (all when ``None``), and each piece's ``(F, 3)`` CM when
    its whole take is streamed as one through the live fusion, pieces in name order (by ``id`` of the
    piece's trajectory).  A ValueError names a take of ``takes`` that the run does not have."""
    groups = run_takes(run, takes)
    coms = {}
    for rows in groups.values():
        clips = [r["traj"].clip for r in rows]
        sp = StreamingPredictor(runner, delay=delay, method="fusion", start=clips[0].com[0], fusion_settings=settings)
        est = sp.push_all(np.concatenate([c.joints for c in clips]), np.concatenate([c.lumbar for c in clips]))
        com = np.array([e.com for e in est])
        ends = np.cumsum([c.n_frames for c in clips])
        for r, stop, clip in zip(rows, ends, clips):
            coms[id(r["traj"])] = com[stop - clip.n_frames:stop]
    return {**run, "clips": [r for rows in groups.values() for r in rows]}, coms


def take_score(run: dict, runner: Runner, delay: int, settings: dict, takes: list[str] | None) -> dict:
    """:func:`score`'s figures of the pieces of ``run`` when each take is one live stream (:func:`take_streams`)."""
    kept, coms = take_streams(run, runner, delay, settings, takes)
    return summary(metric_rows(kept, "fused", lambda traj: com_track(traj.clip, coms[id(traj)])))


def summary(rows: list[dict]) -> dict:
    """Mean end drift (% of path, clips ≥ 1 m), clips beyond lowest-joint + 1 point, short clips more
    than 5 cm off and mean cumulative error at 5 m of the method ``fused`` in ``metric_rows``' rows."""
    long = [r for r in rows if r["path_cm"] >= L.LONG_CM]
    short = [r for r in rows if r["path_cm"] < L.LONG_CM]
    cum = [r["methods"]["fused"]["cum_err_5m"] for r in rows if not math.isnan(r["methods"]["fused"]["cum_err_5m"])]
    return {"mean_pct": L.mean_pct(long, "fused") if long else math.nan, "long": len(long),
            "beyond_lj": len(L.beyond_lowest_joint(long, "fused")), "short": len(short),
            "short_far": sum(L.cm(r, "fused") > L.SHORT_CM for r in short),
            "cum_err_5m": float(np.mean(cum)) if cum else math.nan}


def network_alone(run: dict) -> str:
    """The network's own mean end drift (% of path, clips ≥ 1 m) and its clips beyond lowest-joint + 1."""
    rows = [r for r in metric_rows(run, "net", lambda traj: traj) if r["path_cm"] >= L.LONG_CM]
    return (f"{run['source']} {L.mean_pct(rows, 'net'):.2f} % ({len(L.beyond_lowest_joint(rows, 'net'))}/{len(rows)} "
            "beyond lj+1)" if rows else f"{run['source']} –")


def line(source: str, s: dict) -> str:
    """One run's figures (:func:`summary`) in one line, after its source."""
    return f"{source} {figures_text(s)}"


def figures_text(s: dict) -> str:
    """The figures of :func:`summary`, as :func:`line` prints them."""
    cum = "–" if math.isnan(s["cum_err_5m"]) else f"{s['cum_err_5m']:.2f} cm"
    return (f"{s['mean_pct']:.2f} % ({s['beyond_lj']}/{s['long']} beyond lj+1, "
            f"{s['short_far']}/{s['short']} short > 5 cm, 5 m {cum})")


def settings_label(settings: dict) -> str:
    """``--set`` settings as they are printed: ``key=value, ...``."""
    return ", ".join(f"{k}={v}" for k, v in settings.items())


def report(runs: list[dict], settings: dict) -> None:
    """Print the network alone and the default's figures on every run and, with ``settings``, theirs."""
    print("network alone:\n  " + "\n  ".join(network_alone(run) for run in runs))
    variants = [("default", {})] + ([(settings_label(settings), settings)] if settings else [])
    for label, kw in variants:
        print(f"{label}:\n  " + "\n  ".join(line(run["source"], score(run, kw)) for run in runs))


def live_report(runs: list[dict], delays: list[int], settings: dict, by_take: bool = False,
                takes: list[str] | None = None) -> None:
    """Print the offline default's figures on every run, then the live fusion's at each delay: each
    clip its own stream, or with ``by_take`` each take one stream (only ``takes``, if given)."""
    print("offline default:\n  " + "\n  ".join(line(run["source"], score(run, {})) for run in runs))
    runners = [Runner(run["model"], threads=1) for run in runs]  # each network loaded once, for every delay
    named = settings_label(settings)
    how = ", each take one stream" if by_take else ""
    for d in delays:
        print(f"live, D = {d}{how}{', ' + named if named else ''}:\n  " + "\n  ".join(
            line(run["source"], live_figures(run, runner, d, settings, by_take, takes)) for run, runner in zip(runs, runners)),
            flush=True)


def live_figures(run: dict, runner: Runner, delay: int, settings: dict, by_take: bool, takes: list[str] | None) -> dict:
    """The live figures of one run: each clip its own stream, or with ``by_take`` each take one."""
    return take_score(run, runner, delay, settings, takes) if by_take else live_score(run, runner, delay, settings)


def refresh(path: Path, runs: dict[str, dict]) -> None:
    """Recompute, in one ``metrics.json`` of ``scripts/loso_eval.py``, every method of the clips whose
    default fusion or ``foot-locking`` changed (see the module's docstring); prints what changed."""
    d = json.loads(path.read_text())
    if d["source"] not in runs:
        raise SystemExit(f"{path}: no stored run of source {d['source']!r} among the runs given")
    trajs = {r["file"]: r["traj"] for r in runs[d["source"]]["clips"]}
    for row in d["clips"]:
        methods = row.get("methods")
        if not methods:
            continue
        if row["file"] not in trajs:
            raise SystemExit(f"{path}: {row['file']} is not in the stored run of {d['source']}")
        traj = trajs[row["file"]]
        now = {"fusion": fuse(traj), "foot-locking": predict_method(traj.clip, "foot-locking", step=1)}
        if all(abs(kept_metrics(t, traj.clip)["end_drift_cm"] - methods[m]["end_drift_cm"]) <= 1e-3
               for m, t in now.items()):
            continue
        baselines = [m for m in ("foot-locking", "foot-locking-v2", "lowest-joint") if m in methods]
        new = {m: kept_metrics(t, traj.clip) for m, t in method_tracks(traj, baselines).items() if m in methods}
        if abs(new["unet"]["end_drift_cm"] - methods["unet"]["end_drift_cm"]) > 1e-3:
            raise SystemExit(f"{path}: {row['file']}: the stored run's network ends "
                             f"{new['unet']['end_drift_cm']} cm off, the metrics say "
                             f"{methods['unet']['end_drift_cm']} cm: not the same network run")
        changed = [m for m in new if abs(new[m]["end_drift_cm"] - methods[m]["end_drift_cm"]) > 1e-3]
        print(f"{path}: {row['file']}: {len(changed)} of {len(methods)} methods changed; the default "
              f"{methods['fusion']['end_drift_pct']:.2f} -> {new['fusion']['end_drift_pct']:.2f} %, foot-locking "
              f"{methods['foot-locking']['end_drift_pct']:.2f} -> {new['foot-locking']['end_drift_pct']:.2f} %")
        methods.update(new)
    path.write_text(json.dumps(d, default=float))  # as loso_eval.py writes it


BAR_METHODS = ("default", "unet", "foot-locking", "lowest-joint")


def bar_rows(run: dict) -> list[dict]:
    """``loso_table``'s rows of one stored run with the methods of :data:`BAR_METHODS`: the default
    fusion, the stored network alone, ``foot-locking`` and the stored lowest-joint locking."""
    rows = []
    for r in run["clips"]:
        traj, clip = r["traj"], r["traj"].clip
        rows.append({"file": r["file"], "path_cm": r["path_cm"], "methods": {
            "default": kept_metrics(fuse(traj), clip), "unet": kept_metrics(traj, clip),
            "foot-locking": kept_metrics(predict_method(clip, "foot-locking", step=1), clip),
            "lowest-joint": r["lowest-joint"]}})
    return rows


def bars_line(label: str, rows: list[dict]) -> str:
    """One line of :func:`bars`: the means, the default's interval (its own draws, seed 0) and the
    per-clip bars of ``rows``."""
    long = [r for r in rows if r["path_cm"] >= L.LONG_CM]
    short = [r for r in rows if r["path_cm"] < L.LONG_CM]
    text = f"{label}: {len(long)} clips >= 1 m, {len(short)} shorter"
    if long:
        own = np.array([L.pct(r, "default") for r in long])
        rng = np.random.default_rng(0)
        lo, hi = np.percentile(own[rng.integers(0, len(own), (L.BOOTSTRAP_DRAWS, len(own)))].mean(axis=1), [2.5, 97.5])
        parts = " · ".join(f"{m} {L.mean_pct(long, m):.2f}" for m in BAR_METHODS[1:])
        text += (f"; default {own.mean():.2f} % [{lo:.2f}, {hi:.2f}] · {parts}; beyond lj+1 "
                 f"{len(L.beyond_lowest_joint(long, 'default'))}, beyond its parts + 1 "
                 f"{len(L.beyond_parts(long, 'default'))}")
    if short:
        text += f"; short > 5 cm {sum(L.cm(r, 'default') > L.SHORT_CM for r in short)}"
    return text


def bars(runs: list[dict], kinds: bool) -> None:
    """Print :func:`bars_line` per source (runs of one source pooled) and, with ``kinds``, per kind
    (its clips ≥ 1 m)."""
    pooled: dict[str, list[dict]] = {}
    for run in runs:
        pooled.setdefault(run["source"], []).extend(bar_rows(run))
    for source, rows in pooled.items():
        print(bars_line(source, rows))
        if not kinds:
            continue
        by_kind: dict[str, list[dict]] = {}
        for r in rows:
            if (kind := L.kind_of(source, r["file"])) is not None and r["path_cm"] >= L.LONG_CM:
                by_kind.setdefault(kind, []).append(r)
        for kind, kr in sorted(by_kind.items(), key=lambda kv: -len(kv[1])):
            print("  " + bars_line(kind, kr))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="run the network once per clip and store the runs")
    b.add_argument("source")
    b.add_argument("model", help="checkpoint, .onnx or shipped name")
    b.add_argument("inputs", nargs="+")
    b.add_argument("--out", type=Path, required=True)
    b.add_argument("--manifest")
    b.add_argument("--split", default="test")
    r = sub.add_parser("run", help="fuse the stored runs with the defaults and with --set")
    r.add_argument("runs", nargs="+", type=Path)
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a fuse() setting")
    v = sub.add_parser("live", help="stream the stored clips through the live fusion at each --delay")
    v.add_argument("runs", nargs="+", type=Path)
    v.add_argument("--delay", type=int, action="append", metavar="D", help=f"frames at 100 Hz (default {DEFAULT_DELAY}); repeatable")
    v.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a fuse() setting")
    v.add_argument("--takes", nargs="?", const="", default=None, metavar="NAME,...",
                   help="each take (pieces NAME_NNN) one stream; only the takes named, if any")
    c = sub.add_parser("bars", help="the default, its parts and lowest-joint locking per source, with issue 13's bars")
    c.add_argument("runs", nargs="+", type=Path)
    c.add_argument("--kinds", action="store_true", help="also per kind of motion, where the names say it")
    f = sub.add_parser("refresh", help="bring loso_eval.py's metrics up to date from the stored runs")
    f.add_argument("runs", nargs="+", type=Path)
    f.add_argument("--metrics", nargs="+", type=Path, required=True)
    args = ap.parse_args(argv)
    if args.command == "refresh":
        runs = {(run := pickle.loads(p.read_bytes()))["source"]: run for p in args.runs}
        for path in args.metrics:
            refresh(path, runs)
        return 0
    if args.command == "bars":
        bars([pickle.loads(p.read_bytes()) for p in args.runs], args.kinds)
        return 0
    if args.command == "build":
        build(args.source, args.model, args.inputs, args.out, args.manifest, args.split)
        return 0
    try:
        settings = parse_settings(args.set, reserved=STREAM_DECIDED if args.command == "live" else ())
    except ValueError as e:
        ap.error(str(e))
    runs = [pickle.loads(p.read_bytes()) for p in args.runs]
    if args.command == "live":
        takes = args.takes.split(",") if args.takes else None
        try:
            for run in runs if takes else []:  # before the minutes of the offline figures
                run_takes(run, takes)
        except ValueError as e:
            ap.error(str(e))
        live_report(runs, args.delay or [DEFAULT_DELAY], settings, args.takes is not None, takes)
    else:
        report(runs, settings)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
