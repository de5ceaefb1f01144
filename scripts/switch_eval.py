"""A per-clip switch between the learned and the pose-based contacts, measured by leave one source
out on ``scripts/loso_eval.py`` outputs (docs/results.md, "A per-clip switch").

    python scripts/switch_eval.py LOSO_DIR INDIST_DIR

For every clip: R, how far the network's path leaves the foot-locking path (the offline form of
:func:`stride.prediction.fusion.clip_disagreement`, on the stored CM tracks), and the end drift of
the default fusion (A) and of the fusion with pose-based contacts and stance weight 1 (B).  For
each threshold τ, the switch takes B where R > τ.  LOSO_DIR holds one folder per source (the
held-out models' runs), INDIST_DIR the shipped u-net's run on the Bandai test split (``bandai-test``).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from loso_table import NO_SWITCH as A
from stride.evaluation import metrics as M

B = "fusion, standing lowest, pose contacts, stance 1, lock_bias 1.05"
TAUS = (0.3, 0.4, 0.5, 0.6, 0.8, 1.0)


def clips(folder: Path) -> np.ndarray:
    """``(clips, 6)``: R, reference path cm, drift % of A and B, cum. error 5 m of A and B."""
    rows = [r for r in json.loads((folder / "metrics.json").read_text())["clips"] if "methods" in r]
    out = []
    for r in rows:
        z = np.load(folder / f"{Path(r['file']).stem}.npz")
        u, f = (z[k][:, [0, 2]] for k in ("unet", "foot-locking"))
        off = np.linalg.norm(np.diff(u, axis=0) - np.diff(f, axis=0), axis=1).sum()
        R = off / max(M.path_length(z["foot-locking"])[-1], 1e-6)
        drift = [M.end_drift(z[k], z["reference"])[1] for k in (A, B)]
        out.append([R, M.path_length(z["reference"])[-1], *drift,
                    r["methods"][A]["cum_err_5m"], r["methods"][B]["cum_err_5m"]])
    return np.array(out, float)


def main(argv: list[str] | None = None) -> int:
    loso, indist = (Path(a) for a in (argv or sys.argv[1:])[:2])
    data = {p.name: clips(p) for p in sorted(loso.iterdir()) if (p / "metrics.json").exists()}
    bandai = clips(indist / "bandai-test")
    drift = lambda a, tau: float(np.where(a[:, 0] > tau, a[:, 3], a[:, 2])[a[:, 1] >= 100].mean())  # noqa: E731
    cum = lambda tau: float(np.nanmean(np.where(bandai[:, 0] > tau, bandai[:, 5], bandai[:, 4])))  # noqa: E731
    print("| τ | " + " | ".join(data) + " | mean | Bandai test in distribution, cm at 5 m |")
    print("|---|" + "---|" * (len(data) + 2))
    for tau in (*TAUS, np.inf):
        d = [drift(a, tau) for a in data.values()]
        print(f"| {tau:g} | " + " | ".join(f"{v:.2f}" for v in d) + f" | {np.mean(d):.2f} | {cum(tau):.2f} |")
    ok = [t for t in TAUS if cum(t) <= 7.0]  # issue 13's in-distribution target
    print("\n| held-out source | τ chosen on the others | its drift there | without the switch |\n|---|---|---|---|")
    for s, a in data.items():
        t = min(ok, key=lambda t: np.mean([drift(b, t) for o, b in data.items() if o != s]))
        print(f"| {s} | {t:g} | {drift(a, t):.2f} | {drift(a, np.inf):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
