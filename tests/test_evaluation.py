"""`stride evaluate` end to end on the bundled clips with the shipped models."""
from __future__ import annotations

import json

import numpy as np

from stride.cli import main
from stride.io import SAMPLE_DIR


def test_evaluate_writes_report_metrics_and_figures(tmp_path):
    report = tmp_path / "report"
    rc = main(["evaluate", str(SAMPLE_DIR), "--methods", "fusion,unet,cnn,foot-locking", "--report", str(report),
               "--workers", "2", "--cleanup"])
    assert rc == 0
    m = json.loads((report / "metrics.json").read_text())
    assert m["clips"] == 3 and not m["failed"]
    for method in ("fusion", "unet", "cnn", "foot-locking"):
        c = m["methods"][method]["overall"]["clip_mean"]
        assert np.isfinite(c["end_drift_cm"]) and c["end_drift_cm"] >= 0
        assert len(m["methods"][method]["per_clip"]) == 3
    # the shipped u-net on the bundled walk: far better than nothing (path 7.4 m)
    walk = {r["file"]: r for r in m["methods"]["fusion"]["per_clip"]}["bandai_walk.bvh"]
    assert walk["end_drift_pct"] < 10.0
    clean = m["cleanup"]["clean"]
    assert clean["clean"]["contact_sliding"] < 0.5 * clean["raw"]["contact_sliding"]
    text = (report / "report.md").read_text()
    assert "Table 1" in text and "Foot clean-up" in text
    rigs = [line for line in text.splitlines() if line.startswith("| ") and "joints, root" in line]
    assert len(rigs) == 1 and "| 3 | 2 |" in rigs[0]  # the bundled clips: one rig, 3 clips, 2 travel >= 1 m
    for png in ("error_density.png", "cumulative_error.png"):
        assert (report / png).stat().st_size > 10_000


def test_methods_with_checkpoints(tmp_path):
    import pytest

    from stride.evaluation.report import evaluate_files, parse_methods
    from stride.nn.model import MODELS_DIR

    labels, table = parse_methods("unet,abl=runs/a/best.pt,new=fusion:runs/b/best.pt")
    assert labels == ["unet", "abl", "new"]
    assert table == {"unet": ("unet", None), "abl": ("unet", "runs/a/best.pt"), "new": ("fusion", "runs/b/best.pt")}
    with pytest.raises(ValueError, match="unknown method 'magic'"):
        parse_methods("magic")
    with pytest.raises(ValueError, match="twice"):
        parse_methods("unet,unet")
    # a labelled copy of the shipped u-net gives the u-net's numbers
    labels, table = parse_methods(f"unet,copy={MODELS_DIR / 'unet.pt'}")
    records = evaluate_files([str(SAMPLE_DIR / "bandai_walk.bvh")], labels, table, step=8, workers=1, progress=False)
    got = records[0]["methods"]
    assert got["copy"]["end_drift_cm"] == got["unet"]["end_drift_cm"]
