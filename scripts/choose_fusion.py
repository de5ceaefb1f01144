"""Choose the fusion's settings by leave one source out, never on one rig (issue 13, docs/results.md
"Choosing the default across sources").

    python scripts/choose_fusion.py DIR

DIR is a ``scripts/loso_eval.py`` output (one folder per source, each predicted by the model
trained without it).  The candidates are the variants of ``scripts/loso_eval.py`` (``VARIANTS``,
explicit settings; its plain ``fusion`` is the default of the day and left out, and so is the grid
of the switch and the stance handover, ``GRID``, which ``scripts/handover_eval.py`` chooses from).
The score of a candidate on a set of sources is the mean over those sources of its mean end drift (% of path, clips ≥ 1 m), so that every source counts
alike whatever its clip count.  For each source S the candidate with the best score on the
other sources is picked and reported on S: that is the honest estimate of how the choice does
on a source it has not seen.  The candidate with the best score on every source is the one to
make the default.  With ``--in-distribution``, only candidates that also hold in distribution
(the default network, `stride.nn.files.DEFAULT_MODEL`, on the Bandai test split: at most 7 cm cumulative error at 5 m, issue 13's
target) are chosen.  The clips shorter than 1 m are counted apart (ending further off than
lowest-joint locking + 0.5 cm), a second criterion, not part of the score.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from loso_eval import GRID
from loso_table import LJ_MARGIN_CM, cm, pct, sources


def per_source(d: Path) -> tuple[dict[str, dict[str, float]], dict[str, int]]:
    """``{source: {candidate: mean end drift % over its clips >= 1 m}}`` and, per candidate, on how
    many clips < 1 m of all sources it ends more than 0.5 cm further off than lowest-joint locking."""
    out, short = {}, {}
    for s, _, long, shorter in sources(d):
        # the plain "fusion" is the default of the day: left out; the grid is scripts/handover_eval.py's
        names = [m for m in (long or shorter)[0]["methods"] if m.startswith("fusion,") and m not in GRID]
        for m in names:
            short[m] = short.get(m, 0) + sum(cm(r, m) > cm(r, "lowest-joint") + LJ_MARGIN_CM for r in shorter)
        if long:
            out[s] = {m: float(np.mean([pct(r, m) for r in long])) for m in names}
    return out, short


def score(table: dict, sources, candidate: str) -> float:
    return float(np.mean([table[s][candidate] for s in sources]))


IN_DISTRIBUTION_CM = 7.0  # issue 13: the default's cumulative error at 5 m on the Bandai test split


def in_distribution(metrics: Path) -> dict[str, float]:
    """``{candidate: mean cumulative error at 5 m, cm}`` of a loso_eval run of the shipped model on
    the Bandai test split (clips that reach 5 m)."""
    rows = [r for r in json.loads(metrics.read_text())["clips"] if "methods" in r]
    return {m: float(np.nanmean(np.array([r["methods"][m]["cum_err_5m"] for r in rows], dtype=float)))
            for m in rows[0]["methods"]}


def held_out_choices(table: dict, bandai: dict[str, float]) -> dict[str, str]:
    """``{source: candidate}``: for each source of ``table`` (:func:`per_source`), the candidate with
    the best :func:`score` on the other sources, among those every source measured and, with
    ``bandai`` (:func:`in_distribution`), within :data:`IN_DISTRIBUTION_CM` there."""
    sources = sorted(table)
    candidates = sorted(set.intersection(*(set(v) for v in table.values())))
    if bandai:
        candidates = [c for c in candidates if bandai.get(c, np.inf) <= IN_DISTRIBUTION_CM]
    return {s: min(candidates, key=lambda c: score(table, [o for o in sources if o != s], c)) for s in sources}


def tables(d: Path, indist: Path | None = None) -> list[str]:
    """The candidates' table and the held-out choice table (markdown lines).  With ``indist``
    (:func:`in_distribution`), only candidates within :data:`IN_DISTRIBUTION_CM` there are chosen."""
    table, short = per_source(d)
    sources = sorted(table)
    candidates = sorted(set.intersection(*(set(v) for v in table.values())))
    bandai = in_distribution(indist) if indist else {}
    out = ["| candidate | " + " | ".join(sources) + " | mean of the sources | clips < 1 m beyond lowest-joint + 0.5 cm "
           "| Bandai test, default network: cum. error 5 m, cm |", "|---|" + "---|" * (len(sources) + 3)]
    for c in sorted(candidates, key=lambda c: score(table, sources, c)):
        out.append(f"| {c} | " + " | ".join(f"{table[s][c]:.2f}" for s in sources)
                   + f" | {score(table, sources, c):.2f} | {short[c]} | {bandai.get(c, float('nan')):.2f} |")
    if bandai:
        candidates = [c for c in candidates if bandai.get(c, np.inf) <= IN_DISTRIBUTION_CM]
    out += ["", "| held-out source | chosen on the other sources | its mean drift there, % | the fusion before issue 13 |",
            "|---|---|---|---|"]
    for s, best in held_out_choices(table, bandai).items():
        out.append(f"| {s} | {best} | {table[s][best]:.2f} | {table[s]['fusion, before issue 13']:.2f} |")
    best = min(candidates, key=lambda c: score(table, sources, c))
    out += ["", f"Chosen on every source: **{best}** ({score(table, sources, best):.2f} % mean of the source means)."]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--in-distribution", type=Path, help="loso_eval metrics.json of the default network on the Bandai "
                    "test split: only candidates within 7 cm at 5 m there are chosen")
    args = ap.parse_args(argv)
    print("\n".join(tables(args.dir, args.in_distribution)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
