"""Fill the tables of docs/results.md from the JSON files that scripts/results.sh writes.

Every table in docs/results.md sits between ``<!-- BEGIN name -->`` and ``<!-- END name -->``;
this script rewrites what is between them, so no number in that file is typed by hand:

    python scripts/results_tables.py            # after bash scripts/results.sh
    python scripts/results_tables.py --check    # exit 1 if docs/results.md is out of date

A table whose JSON is missing is left as it is (and named on stderr).
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

from stride.nn.files import DEFAULT_MODEL

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
DOC = ROOT / "docs" / "results.md"
BAR_PATH_CM = 100.0  # issue 8: clips that travel at least 1 m


def load(name: str):
    p = RESULTS / name
    return json.loads(p.read_text()) if p.exists() else None


def f(v, nd=1) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:,.{nd}f}"


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def best_marks(rows: list[list[str]], cols: list[int], lower=True) -> None:
    """Bold the best value of each column ``cols`` in place."""
    for c in cols:
        vals = [(float(r[c].replace(",", "")), i) for i, r in enumerate(rows) if r[c] not in ("–", "")]
        if vals:
            i = (min if lower else max)(vals)[1]
            rows[i][c] = f"**{rows[i][c]}**"


def table1(metrics: dict) -> str:
    rows = []
    for m, s in metrics["methods"].items():
        t = s["overall"]["table1_pooled_frames"]
        rows.append([m] + [f(t.get(k), 3) for k in ("mu_f", "mu_l", "mu_v", "sigma_f", "sigma_l", "sigma_v")])
    best_marks(rows, [4, 5, 6])
    return table(["method", "μ_f", "μ_l", "μ_v", "σ_f", "σ_l", "σ_v"], rows)


def drift(metrics: dict, columns=("cum_err_1m", "cum_err_2m", "cum_err_5m", "cum_err_7m", "disp_err_2s",
                                  "disp_err_5s", "disp_err_10s", "end_drift_cm", "end_drift_pct")) -> str:
    names = {"cum_err_1m": "cum. 1 m", "cum_err_2m": "2 m", "cum_err_5m": "5 m", "cum_err_7m": "7 m",
             "disp_err_2s": "2 s", "disp_err_5s": "5 s", "disp_err_10s": "10 s", "end_drift_cm": "end drift cm",
             "end_drift_pct": "end drift %"}
    rows = []
    for m, s in metrics["methods"].items():
        c = s["overall"]["clip_mean"]
        rows.append([m] + [f(c.get(k)) for k in columns] + [f(c.get("foot_sliding"), 3), f(c.get("jitter"), 0),
                                                            f(s.get("stationary_max_excursion_cm"))])
    best_marks(rows, [1 + list(columns).index(k) for k in ("cum_err_5m", "end_drift_cm", "end_drift_pct")
                      if k in columns])
    return table(["method"] + [names[k] for k in columns] + ["foot sliding", "jitter m/s³", "idle excursion cm"], rows)


def by_class(metrics: dict, classes=("walk", "walk-turn-left", "walk-turn-right", "walk-back", "walk-left", "run",
                                     "dash", "wave-both-hands", "raise-up-both-hands")) -> str:
    methods = list(metrics["methods"])
    rows = []
    for cls in classes:
        n = next((s["by_class"][cls].get("n_clips") for s in metrics["methods"].values() if cls in s["by_class"]), 0)
        row = [f"{cls} ({n})"]
        for m in methods:
            c = metrics["methods"][m]["by_class"].get(cls, {}).get("clip_mean", {})
            v = c.get("cum_err_5m")
            row.append(f(v) if v is not None and math.isfinite(v) else f(c.get("end_drift_cm")) + " (drift)")
        rows.append(row)
    return table(["class (clips): cum. err 5 m, or end drift cm when shorter"] + methods, rows)


def rigs_bar(metrics: dict, default="fusion", rival="foot-locking") -> str:
    methods = list(metrics["methods"])
    per = {m: {r["file"]: r for r in metrics["methods"][m]["per_clip"]} for m in methods}
    files = list(per[methods[0]])
    rows, long = [], []
    for name in files:
        path = per[methods[0]][name]["path_cm"]
        row = [name.replace(".bvh", ""), f(path / 100, 2)] + [f(per[m][name]["end_drift_pct"]) for m in methods]
        if path >= BAR_PATH_CM:
            long.append(name)
        rows.append(row)
    if default in per and rival in per and long:
        wins = sum(per[default][n]["end_drift_pct"] < per[rival][n]["end_drift_pct"] for n in long)
        mean = {m: sum(per[m][n]["end_drift_pct"] for n in long) / len(long) for m in methods}
        rows.append([f"**mean over the {len(long)} clips ≥ 1 m**", ""] + [f"**{f(mean[m])}**" for m in methods])
        rows.append([f"**{default} below {rival}**", "", f"**{wins} of {len(long)}**"] + [""] * (len(methods) - 1))
    return table(["clip", "path m"] + methods, rows)


def suit_sliding(metrics: dict, clip: str = "perception-neuron_down.bvh") -> str:
    """Foot sliding on the IMU-suit clip: every method against the suit's own root."""
    rows = []
    for m, s in metrics["methods"].items():
        r = next((x for x in s["per_clip"] if x["file"] == clip), None)
        if r is not None:
            rows.append([m, f(r.get("foot_sliding"), 3)])
            own = r.get("reference_foot_sliding")
    if not rows:
        return "(clip not evaluated)"
    return table(["root of the Perception Neuron clip", "foot sliding, cm per 1/100 s (peers.md)"],
                 [["the suit's own root", f(own, 3)]] + rows)


def diagnosis(d: dict, d_fusion: dict | None) -> str:
    rows = []
    for label, r in d["alterations"].items():
        row = [label, f(r["end_shift_pct_mean"], 2), f(r["end_shift_pct_max"], 2), f(r["height_change_cm"], 2)]
        if d_fusion:
            q = d_fusion["alterations"].get(label, {})
            row += [f(q.get("end_shift_pct_mean"), 2), f(q.get("end_shift_pct_max"), 2)]
        rows.append(row)
    head = ["alteration", f"{d['method']} mean %", "max %", "height change cm"]
    if d_fusion:
        head += [f"{d_fusion['method']} mean %", "max %"]
    return table(head, rows)


def latency(d: dict) -> str:
    delays = list(d["delay"])
    out = table(["D (frames at 100 Hz)"] + delays,
                [["cum. error 2 m (cm)"] + [f(d["delay"][k]["cum_err_2m"], 2) for k in delays],
                 ["cum. error 5 m (cm)"] + [f(d["delay"][k]["cum_err_5m"], 2) for k in delays],
                 ["σ_f (cm/frame)"] + [f(d["delay"][k]["sigma_f"], 3) for k in delays]])
    if "streaming" in d:  # cumulative error at 5 m per window stride k (a window every k frames, k <= D + 1)
        strides = list(d["streaming"])
        rows = [[f"k = {k}"] + [f(d["streaming"][k][D]["cum_err_5m"], 2) if D in d["streaming"][k] else "—"
                                for D in delays] for k in strides]
        out += "\n\n" + table(["cum. error 5 m (cm), stride k \\ D"] + delays, rows)
    steps = list(d["step"])
    return out + "\n\n" + table(["offline step"] + steps,
                                [["cum. error 5 m (cm)"] + [f(d["step"][k]["cum_err_5m"], 2) for k in steps]])


def bench(d: dict) -> str:
    s, o, e = d["streaming"], d["offline"], d["eager_batch1"]
    rows = [[f"streaming, 1 core, {s.get('method', 'unet')}, delay {s.get('delay', '?')}, a window every {s.get('stride', 1)} frames",
             f"**{f(s['frames_per_s'], 0)} frames/s** = {f(s['frames_per_s'] / 100, 0)} streams at 100 Hz; per push "
             f"p50 {f(s['latency_p50_ms'], 3)} ms, p99 {f(s['latency_p99_ms'], 2)} ms, max {f(s.get('latency_max_ms', float('nan')), 2)} ms",
             "—"],
            *([[f"streaming, 1 core, the default method ({d['streaming_default_method']['method']}), delay "
                f"{d['streaming_default_method']['delay']}",
                f"**{f(d['streaming_default_method']['frames_per_s'], 0)} frames/s** = "
                f"{f(d['streaming_default_method']['frames_per_s'] / 100, 0)} streams at 100 Hz; per push p50 "
                f"{f(d['streaming_default_method']['latency_p50_ms'], 3)} ms, p99 "
                f"{f(d['streaming_default_method']['latency_p99_ms'], 2)} ms, max "
                f"{f(d['streaming_default_method']['latency_max_ms'], 2)} ms", "≥ 20 streams"]]
              if "streaming_default_method" in d else []),
            [f"offline, {o['threads']} cores, step {d['step']}", f"**{f(o['frames_per_s'], 0)} frames/s**", "—"],
            ["eager PyTorch, batch 1, 1 core (paper-style baseline, same run)",
             f"{f(e['frames_per_s'], 0)} frames/s ({f(e['latency_ms'], 2)} ms/window)", "—"],
            ["streaming vs eager batch 1", f"**{f(d['speedup_streaming_vs_eager_batch1'])}×**", "≥ 10×"],
            ["offline vs eager batch 1", f"**{f(o['frames_per_s'] / e['frames_per_s'])}×**", "≥ 40×"],
            ["FLOPs per window", f"{f(d['flops_per_window'] / 1e6, 2)} M (2 × conv MACs)", "—"],
            [f"share of the measured peak (1-thread fp32 GEMM, {f(d['core_peak_gflops_measured'], 0)} GFLOP/s per core)",
             f"streaming {f(100 * s['fraction_of_core_peak'])} % of one core; offline "
             f"{f(100 * o.get('fraction_of_peak_all_cores', float('nan')))} % of {o['threads']} cores", "—"]]
    return table(["measurement", "result", "target"], rows)


def live_fusion(d: dict) -> str:
    delays = sorted({r["delay"] for r in d["rows"] if r["delay"] is not None})
    get = {(r["method"], r["delay"]): r for r in d["rows"]}
    off = get[("offline fusion", None)]
    rows = [[f"{m}, cum. error 5 m (cm), Bandai"] + [f(get[(m, D)]["cum_err_5m"], 2) for D in delays]
            + [f(off["cum_err_5m"], 2) if m == "fusion" else "—"] for m in ("fusion", "unet")]
    rows += [[f"{m}, end drift (% of path), other rigs"] + [f(get[(m, D)]["other_rigs_end_drift_pct"], 2) for D in delays]
             + [f(off["other_rigs_end_drift_pct"], 2) if m == "fusion" else "—"] for m in ("fusion", "unet")]
    return table(["streamed, D (frames at 100 Hz)"] + [str(D) for D in delays] + ["offline"], rows)


def cleanup(d: dict) -> str:
    c = d["summary"]["clean"]
    rows = [[label, f(c[k]["foot_sliding"], 3), f(c[k]["contact_sliding"], 3), f(c[k]["penetration_cm"], 3),
             f(c[k]["cum_err_5m"])] for label, k in (("reference (mocap)", "reference"), ("raw u-net", "raw"),
                                                      ("`--clean-feet` (the default)", "clean"))]
    out = table(["motion", "foot sliding (peers.md)", "sliding during reference contacts", "penetration cm",
                 "cum. err 5 m cm"], rows)
    fl = d["summary"]["flight"]
    rows = [[k, f(v["height_err_air_cm"], 2), f(v["horiz_err_air_cm_per_frame"], 3), f(v["cum_err_5m_cm"])]
            for k, v in fl.items() if isinstance(v, dict)]
    return out + "\n\n" + table(["flight handling", "airborne height error cm", "airborne horizontal error cm/frame",
                                 "cum. err 5 m cm"], rows) + (
        f"\n\n({fl['clips']} run/dash clips, {fl['airborne_frames']:,} reference-airborne frames at 100 Hz.)")


HISTORIES = RESULTS / "ablations" / "histories.json"


def histories(runs: Path, save: bool = True) -> dict[str, list[dict]]:
    """Training histories of the ablation runs: read from ``runs/ablations/*/history.json`` when
    the runs are here (and, with ``save``, copied to docs/results/ablations/histories.json), else
    that copy."""
    found = {p.parent.name: json.loads(p.read_text()) for p in sorted(runs.glob("*/history.json"))}
    if found and not save:
        return found
    if found:
        HISTORIES.parent.mkdir(parents=True, exist_ok=True)
        HISTORIES.write_text(json.dumps(found, indent=0))
        return found
    return json.loads(HISTORIES.read_text()) if HISTORIES.exists() else {}


def ablations(metrics: dict, hist: dict) -> str:
    rows = []
    for m, s in metrics["methods"].items():
        t, c = s["overall"]["table1_pooled_frames"], s["overall"]["clip_mean"]
        h = hist.get(m, [])
        rows.append([m, f(h[-1]["val_loss"], 4) if h else "–", f(t["sigma_f"], 3), f(t["sigma_l"], 3),
                     f(t["sigma_v"], 3), f(c.get("cum_err_5m")), f(c.get("end_drift_cm"))])
    best_marks(rows, [2, 3, 4, 5, 6])
    return table(["ablation", "val loss*", "σ_f", "σ_l", "σ_v", "cum. err 5 m", "end drift cm"], rows)


def augmentations(hist: dict, epoch: int = 3) -> str:
    base = hist.get("base", [])
    rows = []
    for name, label in (("base", "base: mirror + yaw ±5° + proportions ±15 %"), ("aug-no-mirror", "no mirroring"),
                        ("aug-no-yaw", "no heading noise"), ("aug-no-proportions", "no proportions"),
                        ("aug-rotation-noise", "+ rotation noise σ 3°"), ("aug-rig", "+ synthetic rigs (`--rig 1`)")):
        h = hist.get(name, [])
        v = next((x["val_loss"] for x in h if x["epoch"] == epoch), None)
        b = next((x["val_loss"] for x in base if x["epoch"] == epoch), None)
        if v is not None:
            rows.append([label, f(v, 4), "–" if b is None or name == "base" else f"{100 * (v / b - 1):+.1f} %"])
    return table([f"training (300k windows, from scratch)", f"val loss after epoch {epoch}", "vs base"], rows)


def sweep(d: dict) -> str:
    rows = [[k, f(v["cum_err_5m"]), f(v["end_drift_pct"], 2), f(v["idle_cm"]), f(v["rigs_end_drift_pct"]),
             str(v["rigs_beating_lock"])] for k, v in d["settings"].items()]
    return (f"({d['clips']} validation clips, {d['rig_clips']} other-rig clips ≥ 1 m, model {d['model']})\n\n"
            + table(["fusion setting", "val cum. 5 m", "val end drift %", "val idle cm", "rigs end drift %",
                     "rigs below foot locking"], rows))


def long_clip_mean(metrics: dict, method: str) -> float | None:
    rows = [r for r in metrics["methods"][method]["per_clip"] if r["path_cm"] >= BAR_PATH_CM]
    return sum(r["end_drift_pct"] for r in rows) / len(rows) if rows else None


def retarget(d: dict) -> str:
    keys = ["unet", "unet retargeted", "fusion", "fusion retargeted"]
    rows = [[r["clip"].replace(".bvh", ""), f(r["path_m"], 2)] + [f(r[k]) for k in keys] for r in d["clips"]]
    rows.append(["**mean over clips ≥ 1 m**", ""] + [f"**{f(d['mean_over_clips_1m'][k])}**" for k in keys])
    return f"(model {d['model']}; end-of-clip drift, % of path)\n\n" + table(["clip", "path m"] + keys, rows)


def subsets(bandai: dict, rigs: dict) -> str:
    rows = []
    for m in rigs["methods"]:
        b = bandai["methods"].get(m, {}).get("overall", {})
        rows.append([m, f(b.get("clip_mean", {}).get("cum_err_5m")), f(b.get("table1_pooled_frames", {}).get("sigma_f"), 3),
                     f(long_clip_mean(rigs, m)), f(rigs["methods"][m]["overall"]["clip_mean"].get("end_drift_pct"))])
    return table(["input (u-net alone, 400k windows)", "Bandai test cum. 5 m", "Bandai σ_f",
                  "other rigs ≥ 1 m: end drift %", "all 10 other-rig clips: end drift %"], rows)


def render(save: bool = True) -> dict[str, str]:
    out = {}
    bt, rigs = load("bandai-test/metrics.json"), load("other-rigs/metrics.json")
    if bt:
        out.update(table1=table1(bt), drift=drift(bt), classes=by_class(bt))
    if rigs:
        out.update(rigs_table1=table1(rigs), rigs_drift=drift(rigs, ("cum_err_1m", "cum_err_2m", "disp_err_2s",
                                                                        "end_drift_cm", "end_drift_pct")),
                   rigs_bar=rigs_bar(rigs), suit=suit_sliding(rigs))
    if load("fbx/metrics.json"):
        out["fbx"] = rigs_bar(load("fbx/metrics.json"))
    if load("rig_diagnosis.json"):
        out["diagnosis"] = diagnosis(load("rig_diagnosis.json"), load("rig_diagnosis_fusion.json"))
    if load("latency_curves.json"):
        out["latency"] = latency(load("latency_curves.json"))
    if load("live_fusion.json"):
        out["live_fusion"] = live_fusion(load("live_fusion.json"))
    if load("bench.json"):
        out["bench"] = bench(load("bench.json"))
    if load("flight_cleanup.json"):
        out["cleanup"] = cleanup(load("flight_cleanup.json"))
    hist = histories(ROOT / "runs" / "ablations", save)
    if load("ablations/metrics.json"):
        out["ablations"] = ablations(load("ablations/metrics.json"), hist)
    if "base" in hist:
        out["augmentations"] = augmentations(hist)
    if load("retarget_experiment.json"):
        out["retarget"] = retarget(load("retarget_experiment.json"))
    if load("ablations/metrics.json") and load("input-subsets-rigs/metrics.json"):
        out["subsets"] = subsets(load("ablations/metrics.json"), load("input-subsets-rigs/metrics.json"))
    if load("fusion_sweep.json"):
        out["sweep"] = sweep(load("fusion_sweep.json"))
    if (RESULTS / "loso").is_dir():
        out.update(loso_tables(RESULTS / "loso"))
    if (RESULTS / "loso-only-bandai").is_dir():
        out["loso_recipe"] = recipe_table()
    if (RESULTS / "unseen-sources").is_dir() and (RESULTS / "loso").is_dir():
        out["default_network"] = network_table()
    if (RESULTS / "loso-with-xsens").is_dir() and (RESULTS / "loso-stage1").is_dir():
        out["loso_xsens"] = compare_table(RESULTS / "loso-with-xsens", RESULTS / "loso-stage1", "with the take",
                                          "without")
    if (RESULTS / "loso-stage1").is_dir() and (RESULTS / "loso-session6").is_dir():
        out["loso_stage2"] = compare_table(RESULTS / "loso-stage1", RESULTS / "loso-session6", "one stage",
                                           "two stages")
    import loso_table

    if (RESULTS / "loso-session6").is_dir() and (RESULTS / "loso-session21").is_dir():
        out["loso_retrain"] = compare_table(RESULTS / "loso-session6", RESULTS / "loso-session21", "session 6",
                                            "retrained", fusion=loso_table.NO_FEET_HANDOVER)
    if (RESULTS / "loso-session21").is_dir() and (RESULTS / "loso-session22").is_dir():  # session 22's third stage
        out["loso_stage3"] = compare_table(RESULTS / "loso-session21", RESULTS / "loso-session22", "two stages",
                                           "three", fusion=loso_table.DEFAULT)
    if (RESULTS / "loso-session22").is_dir() and (RESULTS / "loso").is_dir():  # session 23's fourth stage
        out["loso_stage4"] = compare_table(RESULTS / "loso-session22", RESULTS / "loso", "three stages",
                                           "four", fusion=loso_table.DEFAULT)
    if (RESULTS / "unseen-sources").is_dir():
        out["unseen"] = "\n".join(loso_table.drift_rows(RESULTS / "unseen-sources"))
        out["unseen_bars"] = "\n".join(loso_table.bars(RESULTS / "unseen-sources")[0])
    if (RESULTS / "ground").is_dir():  # LAFAN1's full takes in 10-s pieces ("Clips on the ground")
        ground = RESULTS / "ground"
        out["ground"] = "\n".join(loso_table.drift_rows(ground, loso_table.available(ground)))
        out["ground_bars"] = "\n".join(loso_table.bars(ground)[0])
        out["ground_kinds"] = "\n".join(loso_table.kind_rows(ground))
        if (RESULTS / "ground-shipped").is_dir():  # the takes the shipped network never trained on
            out["ground_network"] = ground_network(ground, RESULTS / "ground-shipped")
    if load("suit_feet.json"):
        out["suit_feet"] = suit_feet(load("suit_feet.json"))
    if load("clean_feet.json"):
        out["clean_feet"] = clean_feet(load("clean_feet.json"))
    if load("live_feet.json"):
        out["live_feet"] = live_feet(load("live_feet.json"))
    if load("reference_slip.json") and (RESULTS / "loso").is_dir():
        out["reference_slip"] = reference_slip(RESULTS / "loso", load("reference_slip.json"))
    if load("loso_switch.json"):
        out["switch"] = switch(load("loso_switch.json"))
    if load("loso_handover.json"):
        out["handover"] = handover(load("loso_handover.json"))
    if load("standing_lock.json"):
        out["standing_lock"] = standing_lock(load("standing_lock.json"))
    return out


RECIPE_RUNS = (  # (network, trained on, windows, folder of its loso_eval LAFAN1 run)
    ("`no-lafan1` (the earlier LOSO table)", "Bandai, CMU-on-CC, Xsens", "1.6 M", "loso-with-xsens"),
    ("`no-lafan1-2` (longer)", "Bandai, CMU-on-CC, Xsens", "5.2 M", "loso-longer"),
    ("`bandai-cmu`", "Bandai, CMU-on-CC", "1.8 M", "loso-stage1"),
    ("`bandai-cmu-2` (session 6)", "Bandai, CMU-on-CC", "3.6 M", "loso-session6"),
    ("`bandai-cmu-2` retrained (the LOSO table)", "Bandai, CMU-on-CC", "3.6 M", "loso"),
    ("`bandai-xsens`", "Bandai, Xsens", "1.8 M", "loso-bandai-xsens"),
    ("`only-bandai`", "Bandai", "3.0 M", "loso-only-bandai"),
    ("the shipped `unet`", "Bandai (its own recipe, model card)", "5.4 M", "unseen-sources"),
)


def recipe_table() -> str:
    """What makes a held-out network weak: its LAFAN1 drift by training data and length (the fusion
    without the stance handover, which every run knows)."""
    import loso_table

    rows = []
    for name, data, windows, folder in RECIPE_RUNS:
        long = next((lng for s, _, lng, _ in loso_table.sources(RESULTS / folder) if s == "lafan1"), None)
        if not long:
            continue
        rows.append([name, data, windows, *(f(loso_table.mean_pct(long, m))
                                            for m in ("unet", loso_table.NO_SWITCH, loso_table.NO_HANDOVER))])
    return table(["network", "trained on", "windows", "u-net alone", "fusion without the switch", "fusion with it"], rows)


def network_table() -> str:
    """Choosing the default network: the shipped model of ``unseen-sources`` (the Bandai-only u-net)
    on the sources it never saw against the recipe of DEFAULT_MODEL held out from each (the LOSO
    table), and both on the Bandai test split."""
    import loso_table as L

    def drift(folder: str) -> dict[str, tuple[float, str]]:
        return {s: (L.mean_pct(long, L.DEFAULT), model) for s, model, long, _ in L.sources(RESULTS / folder) if long}

    def bandai(name: str) -> str:
        m = load(f"loso_{name}_bandai_test.json")
        if not m:
            return "–"
        rows = [r["methods"][L.DEFAULT]["cum_err_5m"] for r in m["clips"] if "methods" in r]
        rows = [v for v in rows if not math.isnan(v)]  # the clips that travel 5 m
        return f"{f(sum(rows) / len(rows))} cm (`{name}`)"

    shipped, recipe = drift("unseen-sources"), drift("loso")
    other = next(iter(shipped.values()))[1]  # the model every unseen-sources run used
    rows = [["Bandai test split, cumulative error at 5 m", bandai(other), bandai(DEFAULT_MODEL)]]
    both = [s for s in L.SOURCES if s in shipped and s in recipe]
    rows += [[f"{s}, end drift % of path (clips ≥ 1 m)", *(f"{f(d[s][0])} (`{d[s][1]}`)" for d in (shipped, recipe))]
             for s in both]
    rows.append([f"**mean of these {len(both)} sources**, %", *(f"**{f(sum(d[s][0] for s in both) / len(both))}**"
                                                               for d in (shipped, recipe))])
    return table(["the default fusion with", f"`{other}` (shipped), on sources it never saw",
                  f"`{DEFAULT_MODEL}`'s recipe (held out from the source)"], rows)


def compare_table(before: Path, after: Path, was: str, now: str, fusion: str | None = None) -> str:
    """Two leave-one-source-out runs of the same sources (``was`` → ``now``): per source, the mean end
    drift (% of path, clips ≥ 1 m) of the fusion ``fusion`` (default: the default before the stance
    handover, which every run knows, ``loso_table.NO_HANDOVER``) and of the u-net alone, and the clips
    where the fusion is worse than lowest-joint locking + 1 point."""
    import loso_table as L

    fusion = fusion or L.NO_HANDOVER

    def summary(d: Path) -> dict:
        return {s: (model, long) for s, model, long, _ in L.sources(d)}

    mean = lambda rows, m: f(L.mean_pct(rows, m))  # noqa: E731
    worse = lambda rows: str(len(L.beyond_lowest_joint(rows, fusion)))  # noqa: E731
    a, b = summary(before), summary(after)
    common = [s for s in L.SOURCES if s in a and s in b]
    if len(common) > 1:
        a["all"], b["all"] = (("", [r for s in common for r in d[s][1]]) for d in (a, b))
    rows = []
    for s in (*common, *(["all"] if len(common) > 1 else [])):
        (ma, ra), (mb, rb) = a[s], b[s]
        label = f"**all {len(rb)} clips ≥ 1 m**" if s == "all" else f"{s} ({len(rb)}): `{ma}` → `{mb}`"
        rows.append([label, mean(ra, fusion), mean(rb, fusion), mean(ra, "unet"), mean(rb, "unet"),
                     f"{worse(ra)} → {worse(rb)}"])
    return table([f"source: network {was} → {now}", f"fusion, {was}", f"fusion, {now}", f"u-net alone, {was}",
                  f"u-net alone, {now}", "clips > lowest-joint + 1 pt"], rows)


def ground_network(unseen: Path, seen: Path) -> str:
    """The same pieces of LAFAN1's full takes (``lafan1-takes``) predicted by a network that never saw
    ground work (``unseen``, held out from LAFAN1) and by one trained on LAFAN1's other takes
    (``seen``, on takes it never trained on): per take, the mean end drift (% of path, pieces ≥ 1 m)
    of the default and the network alone under each, of foot locking and lowest-joint locking, and
    the pieces where the default ends beyond lowest-joint + 1 point."""
    import loso_table as L

    def by_file(d: Path) -> tuple[str, dict]:
        model, long = next((model, long) for s, model, long, _ in L.sources(d) if s == "lafan1-takes")
        return model, {r["file"]: r for r in long}

    (name_a, a), (name_b, b) = by_file(unseen), by_file(seen)
    takes: dict[str, list[str]] = {}
    for file in sorted(set(a) & set(b)):
        takes.setdefault(re.sub(r"_\d+\.bvh$", "", file), []).append(file)
    takes["all"] = [file for files in list(takes.values()) for file in files]
    rows = []
    for take, files in takes.items():
        ra, rb = [a[x] for x in files], [b[x] for x in files]
        label = f"**all {len(files)} pieces**" if take == "all" else f"{take} ({len(files)})"
        rows.append([label, f(L.mean_pct(ra, L.DEFAULT)), f(L.mean_pct(rb, L.DEFAULT)), f(L.mean_pct(ra, "unet")),
                     f(L.mean_pct(rb, "unet")), f(L.mean_pct(rb, "foot-locking")), f(L.mean_pct(rb, "lowest-joint")),
                     f"{len(L.beyond_lowest_joint(ra))} → {len(L.beyond_lowest_joint(rb))}"])
    na, nb = (Path(n).stem for n in (name_a, name_b))
    return table(["take (pieces ≥ 1 m)", f"default, `{na}`", f"default, `{nb}`", f"network alone, `{na}`",
                  f"network alone, `{nb}`", "foot-locking", "lowest-joint", "> lowest-joint + 1 pt"], rows)


def switch(d: dict) -> str:
    """The per-clip switch's candidates and the held-out choice (scripts/switch_eval.py --json)."""
    drift, cum = d["drift"], d["bandai_test_cum_err_5m"]
    srcs = list(next(iter(drift.values())))
    rows = [[f"**{c}**" if c == d["chosen"] else c, *(f(v[s], 2) for s in srcs),
             f(sum(v.values()) / len(v), 2), f(cum[c], 2)] for c, v in drift.items()]
    held = [[s, h["chosen"], f(h["drift"], 2), f(h["off"], 2)] for s, h in d["held_out"].items()]
    n = len(held)
    held.append(["**mean**", "", f(sum(h["drift"] for h in d["held_out"].values()) / n, 2),
                 f(sum(h["off"] for h in d["held_out"].values()) / n, 2)])
    return (table(["switch r0–r1 (one number: hard)", *srcs, "mean", "Bandai test in distribution, cm at 5 m"], rows)
            + "\n\n" + table(["held-out source", "switch chosen on the others", "its drift there, %",
                                "without the switch, %"], held))


def standing_lock(d: dict) -> str:
    """Foot locking's standing lock per speed and source, and the held-out choice
    (scripts/standing_lock_eval.py --json): mean % ≥ 1 m · mean cm < 1 m (clips beyond lowest-joint + 0.5 cm)."""
    runs, chosen = d["runs"], d["chosen"]
    names = {"None": "no standing lock (before)", "inf": "both feet down, no speed test",
             "lowest-joint": "lowest-joint locking"}

    def name(k: str) -> str:
        return names[k] if k in names else f"under {float(k):g}"

    def cell(v) -> str:
        pct, cm, beyond = v
        return f(pct, 2) + ("" if cm is None else f" · {f(cm, 2)} cm ({beyond})")

    keys = list(next(iter(runs.values())))
    rows = [[name(k), *(cell(runs[s][k]) for s in runs)] for k in keys]
    held = [[s, name(c), cell(runs[s][c]), cell(runs[s]["None"])]
            for s, c in chosen.items()]
    return (table(["standing lock: the ankles' speed against each other, leg lengths/s", *runs], rows) + "\n\n"
            + table(["held-out source", "chosen on the others", "there", "without a standing lock"], held))


HANDOVER_ROWS = 12


def handover(d: dict) -> str:
    """The grid of the switch and the stance handover: the best :data:`HANDOVER_ROWS` candidates by the
    mean of the source means, the default before the handover and the fusion with neither, then the
    held-out choice (scripts/handover_eval.py --json)."""
    from loso_eval import GRID

    cands = d["candidates"]
    mean = lambda c: sum(cands[c]["drift"].values()) / len(cands[c]["drift"])  # noqa: E731
    srcs = list(cands[d["chosen"]]["drift"])
    shown = sorted(cands, key=mean)[:HANDOVER_ROWS]
    shown += [c for c in (d["before"], next(c for c, sh in GRID.items() if sh == ("off", "off"))) if c not in shown]
    rows = [[*(f"**{x}**" if c == d["chosen"] else x for x in GRID[c]), *(f(cands[c]["drift"][s], 2) for s in srcs),
             f(mean(c), 2), str(cands[c]["beyond_lowest_joint"]), f(cands[c]["bandai_test_cum_err_5m"], 2)]
            for c in shown]
    held = [[s, " / ".join(GRID[h["chosen"]]), f(h["drift"], 2), f(h["before"], 2)] for s, h in d["held_out"].items()]
    n = len(held)
    held.append(["**mean**", "", *(f(sum(h[k] for h in d["held_out"].values()) / n, 2) for k in ("drift", "before"))])
    return (table(["switch r0–r1", "stance handover r0–r1", *srcs, "mean", "clips > lowest-joint + 1 pt",
                   "Bandai test in distribution, cm at 5 m"], rows)
            + "\n\n" + table(["held-out source", "switch / handover chosen on the others", "its drift there, %",
                                "before the handover (switch 0.8–1.2), %"], held))


def loso_tables(d: Path) -> dict[str, str]:
    """Leave one source out (scripts/loso_eval.py folders, scripts/loso_table.py and
    scripts/choose_fusion.py render them)."""
    import choose_fusion
    import loso_table

    indist = RESULTS / f"loso_{DEFAULT_MODEL}_bandai_test.json"  # the default network on the Bandai test split
    return {"loso": "\n".join(loso_table.drift_rows(d)), "loso_bars": "\n".join(loso_table.bars(d)[0]),
            "loso_intervals": "\n".join(loso_table.intervals(d)),
            "loso_kinds": "\n".join(loso_table.kind_rows(d)),
            "loso_choice": "\n".join(choose_fusion.tables(d, indist)),
            "feet_handover": feet_handover(d, indist), "still_standing": still_standing(d, indist),
            "feet_confidence": feet_confidence(d, indist), "direction_check": direction_check(d, indist)}


def feet_handover(d: Path, indist: Path) -> str:
    """The feet handover's ramps (``loso_eval.FEET_R`` × ``FEET_K``) against the default without it
    (:func:`ramp_table`)."""
    import loso_table as L
    from loso_eval import DIRECTION_VARIANTS, FEET_CONFIDENCE_VARIANTS, FEET_VARIANTS

    return ramp_table(d, indist, L.NO_FEET_HANDOVER, list(FEET_VARIANTS), "feet_handover", L.DEFAULT_FEET,
                      "without the feet handover", later=[*FEET_CONFIDENCE_VARIANTS, *DIRECTION_VARIANTS])


def feet_confidence(d: Path, indist: Path) -> str:
    """The feet confidence's ramps (``loso_eval.CONFIDENCE_R`` × ``CONFIDENCE_K``) against the default
    without it (:func:`ramp_table`)."""
    import loso_table as L
    from loso_eval import DIRECTION_VARIANTS, FEET_CONFIDENCE_VARIANTS

    return ramp_table(d, indist, L.NO_FEET_CONFIDENCE, list(FEET_CONFIDENCE_VARIANTS), "feet_confidence",
                      L.NO_DIRECTION_CHECK, "without the feet confidence", later=list(DIRECTION_VARIANTS))


def direction_check(d: Path, indist: Path) -> str:
    """The direction check's settings (``loso_eval.DIRECTION_WINDOWS`` × ``DIRECTION_ANGLES`` ×
    ``DIRECTION_STRAIGHT``) against the default without it (:func:`ramp_table`)."""
    import loso_table as L
    from loso_eval import DIRECTION_VARIANTS

    def describe(v) -> list[str]:
        return ["off", "", ""] if v is None else [f"±{v[0]:g} s", f"{v[1]:g}–{v[2]:g}°", f"{v[3]:g}–{v[4]:g}"]

    return ramp_table(d, indist, L.NO_DIRECTION_CHECK, list(DIRECTION_VARIANTS), "direction_check", L.DEFAULT,
                      "without the direction check", columns=("window", "angle ramp", "straightness ramp"),
                      describe=describe)


def _r_and_k(r) -> list[str]:
    """The cells of a ramp ``(r0, r1, k0, k1)`` on R and log k (``None``: off)."""
    return ["off", ""] if r is None else [f"{r[0]:g}–{r[1]:g}", f"{r[2]:g}–{r[3]:g}"]


def ramp_table(d: Path, indist: Path, base: str, names: list[str], key: str, chosen: str, off: str,
               later: list[str] = (), columns: tuple[str, ...] = ("R ramp", "log k ramp"), describe=_r_and_k) -> str:
    """A ramp (by default ``(r0, r1, k0, k1)``: ``columns`` and ``describe``, the cells of a setting) of
    the setting ``key`` measured on the candidates ``names`` against
    ``base`` (the default without it; ``chosen`` the one made default, in bold): per source the mean
    drift (% of path, clips ≥ 1 m) / the clips beyond lowest-joint + 1 point, and the Bandai test
    split in distribution; then, per held-out source, what ``scripts/choose_fusion.py``'s rule (the
    best mean of the other sources' means, within 7 cm in distribution, among all its candidates)
    picks without it, and how that does on it, against ``base`` (``off``); the candidates of steps made
    after this one (``later``) are left out of that choice, as they were when it was made."""
    import choose_fusion
    import loso_table as L
    from loso_eval import VARIANTS

    long = {s: rows for s, _, rows, _ in L.sources(d) if rows}
    bandai = choose_fusion.in_distribution(indist)
    table_, _ = choose_fusion.per_source(d)

    def cells(n: str, sources) -> list[str]:
        return [f"{L.mean_pct(long[s], n):.2f} / {len(L.beyond_lowest_joint(long[s], n))}" for s in sources]

    srcs = list(long)
    rows = []
    for n in sorted([base, *names], key=lambda n: choose_fusion.score(table_, srcs, n)):
        mark = (lambda x: f"**{x}**") if n == chosen else str
        rows.append([*map(mark, describe(VARIANTS[n][key])), *cells(n, srcs), f"{choose_fusion.score(table_, srcs, n):.2f}",
                     str(sum(len(L.beyond_lowest_joint(long[s], n)) for s in srcs)), f(bandai[n], 2)])
    picks = choose_fusion.held_out_choices({s: {c: v for c, v in row.items() if c not in later}
                                            for s, row in table_.items()}, bandai)
    held, totals = [], {"chosen": [], "off": []}
    for s in srcs:
        c = picks[s]
        held.append([s, c.removeprefix(base + ", ") if c != base else off, *cells(c, [s]), *cells(base, [s])])
        for k, n in (("chosen", c), ("off", base)):
            totals[k].append((L.mean_pct(long[s], n), len(L.beyond_lowest_joint(long[s], n))))
    held.append(["**mean / all clips**", "", *(f"{np.mean([t[0] for t in v]):.2f} / {sum(t[1] for t in v)}"
                                              for v in totals.values())])
    return (table([*columns, *srcs, "mean of the sources", "clips > lowest-joint + 1 pt",
                   "Bandai test in distribution, cm at 5 m"], rows)
            + "\n\n" + table(["held-out source", "chosen on the others", "there: % / clips > lowest-joint + 1 pt",
                                off], held))


def still_standing(d: Path, indist: Path) -> str:
    """The still standing's speeds (``loso_eval.STILL_STANDING``) on the default with the feet handover:
    per source the mean drift (% of path, clips ≥ 1 m), the clips < 1 m ending beyond lowest-joint
    + 0.5 cm and their mean end offset, and the Bandai test split in distribution."""
    import choose_fusion
    import loso_table as L
    from loso_eval import STILL_STANDING_VARIANTS, VARIANTS

    names = [L.DEFAULT_FEET, *STILL_STANDING_VARIANTS]
    rows_ = {s: (long, short) for s, _, long, short in L.sources(d)}
    short = [r for _, sh in rows_.values() for r in sh]
    bandai = choose_fusion.in_distribution(indist)
    rows = []
    for n in names:
        v = VARIANTS[n]["still_standing"]
        beyond = sum(L.cm(r, n) > L.cm(r, "lowest-joint") + L.LJ_MARGIN_CM for r in short)
        drift = [L.mean_pct(long, n) for long, _ in rows_.values() if long]
        label = "off" if v is None else f"{v:g}"
        rows.append([f"**{label}**" if n == L.NO_FEET_CONFIDENCE else label, *(f"{x:.2f}" for x in drift), f"{np.mean(drift):.2f}",
                     f"{beyond} of {len(short)}", f"{np.mean([L.cm(r, n) for r in short]):.2f}", f(bandai[n], 2)])
    return table(["still standing, cm/s", *[s for s, (long, _) in rows_.items() if long], "mean of the sources",
                  "clips < 1 m beyond lowest-joint + 0.5 cm", "their mean end offset, cm",
                  "Bandai test in distribution, cm at 5 m"], rows)


SLIP_BANDS = (0.0, 5.0, 10.0, 20.0, 40.0, math.inf)


def reference_slip(d: Path, slip: dict) -> str:
    """How far each reference lets its planted feet slip (``scripts/reference_slip.py``, % of the
    path) against the leave-one-source-out drift of the default and the baselines (``d``, clips
    ≥ 1 m): per source, then by slip band over every source's clips."""
    import loso_table as L

    methods = (L.DEFAULT, "foot-locking", "lowest-joint")
    pairs = [(s, slip[s][r["file"]], r) for s, _, long, _ in L.sources(d) for r in long if r["file"] in slip.get(s, {})]

    def cells(rows: list[dict]) -> list[str]:
        return [f(np.mean([L.pct(r, m) for r in rows])) for m in methods] + [
            f"{np.mean([L.pct(r, L.DEFAULT) <= 3.0 for r in rows]):.0%}"]

    head = ["default (fusion), %", "foot-locking, %", "lowest-joint, %", "default ≤ 3 %"]
    by_source = []
    for s in dict.fromkeys(p[0] for p in pairs):
        v = [x for src, x, _ in pairs if src == s]
        by_source.append([s, str(len(v)), f(np.median(v)), *cells([r for src, _, r in pairs if src == s])])
    bands = []
    for lo, hi in zip(SLIP_BANDS[:-1], SLIP_BANDS[1:]):
        rows = [r for _, x, r in pairs if lo <= x < hi]
        if rows:
            bands.append([f"{lo:g}–{hi:g} %" if hi < math.inf else f"≥ {lo:g} %", str(len(rows)), *cells(rows)])
    return (table(["source", "clips ≥ 1 m", "reference slip, median % of path", *head], by_source) + "\n\n"
            + table(["reference slip", "clips (every source)", *head], bands))


def suit_feet(d: dict) -> str:
    keys = ("suit", "stride", "stride --clean-feet")
    rows = [[r["file"], *(f(r[k]["planted_sliding"], 3) for k in keys),
             f"{f(r['stride']['end_drift_pct'])} / {f(r['stride --clean-feet']['end_drift_pct'])}"] for r in d["clips"]]
    m = d["mean"]
    rows.append(["**mean**", f(m["suit"], 3), f"{f(m['stride'], 3)} ({m['stride'] / m['suit']:.2f}×)",
                 f"{f(m['stride --clean-feet'], 3)} ({m['stride --clean-feet'] / m['suit']:.2f}×)", ""])
    return table(["clip", "suit's own root", "stride, root only (`--no-clean-feet`)", "stride (default: feet planted)",
                  "end drift % of path: root only / default"], rows)


def clean_feet(d: dict) -> str:
    """The feet planted or not, per source (``scripts/clean_feet_eval.py``): root only → planted."""
    def pair(s, key, nd):
        return f"{f(s[key], nd)} → {f(s[key + '_clean'], nd)}"
    rows = [[f"{s['source']} ({s['clips']})", f(s["slip_file_root"], 1), pair(s, "slip", 1),
             f(s["sliding_file_root"], 3), pair(s, "sliding", 3), pair(s, "drift_pct", 2),
             pair(s, "jerk_mean", 0), pair(s, "jerk_p99", 0), pair(s, "knee_jerk_mean", 0), pair(s, "knee_jerk_p99", 0),
             f"{s['clean_s'] / s['predict_s']:.0%}"] for s in d["sources"]]
    return table(["source (clips)", "support slip, file's root", "support slip: root only → planted",
                  "planted sliding, file's root", "planted sliding: root only → planted",
                  "end drift % (≥ 1 m)", "foot jerk mean, m/s³", "foot jerk p99, m/s³", "knee jerk mean, m/s³",
                  "knee jerk p99, m/s³", "clean-up time / prediction"], rows)


def live_feet(d: dict) -> str:
    """The relay with and without its live foot planting, per source (``scripts/live_feet_eval.py``)."""
    def pair(s, key, nd):
        return f"{f(s[key + '_root_only'], nd)} → {f(s[key + '_planted'], nd)}"
    rows = [[f"{s['source']} ({s['clips']})", f(s["slip_suit"], 1), pair(s, "slip", 1), f(s["sliding_suit"], 3),
             pair(s, "sliding", 3), pair(s, "drift", 2), pair(s, "feet_jerk_mean", 0), pair(s, "feet_jerk_p99", 0),
             pair(s, "knees_jerk_mean", 0), pair(s, "knees_jerk_p99", 0)] for s in d["sources"]]
    return table(["source (clips)", "support slip, file's root", "support slip: relay root only → planted",
                  "planted sliding, file's root", "planted sliding: root only → planted", "end drift % (≥ 1 m)",
                  "foot jerk mean, m/s³", "foot jerk p99, m/s³", "knee jerk mean, m/s³", "knee jerk p99, m/s³"], rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only report whether docs/results.md is up to date")
    ap.add_argument("--doc", type=Path, default=DOC, help="the markdown file to fill (default docs/results.md)")
    args = ap.parse_args()
    doc = args.doc
    text = doc.read_text()
    new = text
    tables = render(save=not args.check)  # --check only reads
    for name in re.findall(r"<!-- BEGIN (\S+) -->", text):
        if name not in tables:
            print(f"results_tables: no data for table {name!r}; left as it is", file=sys.stderr)
            continue
        # .*? takes the old table with its last newline, or nothing in a new, empty block
        new = re.sub(rf"(<!-- BEGIN {re.escape(name)} -->\n).*?(<!-- END {re.escape(name)} -->)",
                     lambda m: m.group(1) + tables[name] + "\n" + m.group(2), new, flags=re.S)
    if args.check:
        print(f"{doc} is " + ("up to date" if new == text else "OUT OF DATE"))
        return int(new != text)
    doc.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
