"""The per-clip switch between the learned and the pose-based contacts, measured by leave one source
out on ``scripts/loso_eval.py`` outputs (docs/results.md, "The per-clip switch").

    python scripts/switch_eval.py LOSO_DIR INDIST_DIR [--json OUT]

For every clip: R, how far the network's path leaves the foot-locking path (the offline form of
:func:`stride.prediction.fusion.clip_disagreement`, on the stored CM tracks), and the tracks of the
fusion without the switch (A) and of the fusion with pose-based contacts and stance weight 1 (B).
A candidate switch (r0, r1) gives λ = :func:`stride.prediction.fusion.switch_weight` (R) and the
track A + λ (B − A), which is exactly what ``fuse(..., switch=(r0, r1))`` returns (a blend of the
two pelvis tracks; the CM is the pelvis plus the pose's offset).  LOSO_DIR holds one folder per
source (the held-out models' runs), INDIST_DIR the default network's run on the Bandai test split
(``bandai-test``).  The candidate of the default is chosen as the fusion's other settings are
(``scripts/choose_fusion.py``): the best mean of the source means among those within 7 cm after
5 m on the Bandai test split, where candidates within :data:`TIE_PT` of the best are tied and the
widest ramp of them wins; and for each source, the candidate chosen the same way without it.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from choose_fusion import IN_DISTRIBUTION_CM
from loso_table import NO_SWITCH as A
from stride.evaluation import metrics as M
from stride.prediction.fusion import switch_weight, track_disagreement

B = "fusion, standing lowest, pose contacts, stance 1, lock_bias 1.05"
CANDIDATES = (*((t, t) for t in (0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.2, 1.5)),
              *((r0, r0 + w) for r0 in (0.3, 0.4, 0.5, 0.6, 0.8, 1.0) for w in (0.2, 0.4)), None)


TIE_PT = 0.05
"""Candidates within this many points of the best mean are tied; of those the widest ramp wins, because
live R changes as the stream goes on, and a hard threshold would flip the output back and forth."""


def name(c) -> str:
    return "off" if c is None else (f"{c[0]:g}" if c[0] == c[1] else f"{c[0]:g}-{c[1]:g}")


def ramp_width(ramp) -> float:
    """r1 − r0 of a ramp ``(r0, r1)`` (0: a hard switch, or ``None``)."""
    return 0.0 if ramp is None else ramp[1] - ramp[0]


WIDTH = {name(c): ramp_width(c) for c in CANDIDATES}
"""Each candidate's ramp width, by name."""


def choose(names: list[str], mean, widths=lambda n: (WIDTH[n],)) -> str:
    """The candidate with the lowest ``mean(name)``, up to :data:`TIE_PT`; among the tied, the widest
    ramp (``widths(name)``: the ramp widths to compare, in order)."""
    best = min(mean(n) for n in names)
    tied = [n for n in names if mean(n) <= best + TIE_PT]
    return min(tied, key=lambda n: (*(-w for w in widths(n)), mean(n)))


def clips(folder: Path) -> list[dict]:
    """Per clip: R, the reference path (cm) and the CM tracks ``ref``, ``a``, ``b`` (F, 3)."""
    rows = [r for r in json.loads((folder / "metrics.json").read_text())["clips"] if "methods" in r]
    out = []
    for r in rows:
        z = np.load(folder / f"{Path(r['file']).stem}.npz")
        u, f = (z[k][:, [0, 2]].astype(float) for k in ("unet", "foot-locking"))
        off, path = track_disagreement(u, f, f)  # CM tracks: net and lock steps differ as the pelvis's do
        out.append({"R": off.sum() / max(path.sum(), 1e-6),
                    "path": M.path_length(z["reference"])[-1], "ref": z["reference"], "a": z[A], "b": z[B]})
    return out


def track(c: dict, cand) -> np.ndarray:
    lam = switch_weight(c["R"], cand)
    return c["a"] + lam * (c["b"] - c["a"])


def source_drift(cs: list[dict], cand) -> float:
    """Mean end drift, % of path, of the clips ≥ 1 m."""
    return float(np.mean([M.end_drift(track(c, cand), c["ref"])[1] for c in cs if c["path"] >= 100]))


def bandai_cum(cs: list[dict], cand) -> float:
    """Mean cumulative error at 5 m, cm, of the clips that travel 5 m."""
    return float(np.nanmean([M.cumulative_error_vs_distance(track(c, cand), c["ref"], (5,))[5] for c in cs]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("loso", type=Path)
    ap.add_argument("indist", type=Path)
    ap.add_argument("--json", type=Path, help="also write the table as JSON")
    args = ap.parse_args(argv)
    data = {p.name: clips(p) for p in sorted(args.loso.iterdir()) if (p / "metrics.json").exists()}
    bandai = clips(args.indist / "bandai-test")
    drift = {name(c): {s: source_drift(cs, c) for s, cs in data.items()} for c in CANDIDATES}
    cum = {name(c): bandai_cum(bandai, c) for c in CANDIDATES}
    mean = lambda c, skip=None: float(np.mean([v for s, v in drift[c].items() if s != skip]))  # noqa: E731
    print("| switch (r0-r1) | " + " | ".join(data) + " | mean | Bandai test in distribution, cm at 5 m |")
    print("|---|" + "---|" * (len(data) + 2))
    for c in drift:
        print(f"| {c} | " + " | ".join(f"{v:.2f}" for v in drift[c].values()) + f" | {mean(c):.2f} | {cum[c]:.2f} |")
    ok = [c for c in drift if cum[c] <= IN_DISTRIBUTION_CM]
    print("\n| held-out source | switch chosen on the others | its drift there | without the switch |\n|---|---|---|---|")
    held = {}
    for s in data:
        c = choose(ok, lambda c: mean(c, skip=s))
        held[s] = {"chosen": c, "drift": drift[c][s], "off": drift["off"][s]}
        print(f"| {s} | {c} | {drift[c][s]:.2f} | {drift['off'][s]:.2f} |")
    best = choose(ok, mean)
    print(f"\nChosen on every source: **{best}** ({mean(best):.2f} %, Bandai test {cum[best]:.2f} cm); the held-out "
          f"rows average {np.mean([h['drift'] for h in held.values()]):.2f} % (without the switch "
          f"{np.mean([h['off'] for h in held.values()]):.2f} %).")
    if args.json:
        args.json.write_text(json.dumps({"drift": drift, "bandai_test_cum_err_5m": cum, "held_out": held,
                                         "chosen": best}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
