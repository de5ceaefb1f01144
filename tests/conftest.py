"""Shared test fixtures: the bundled sample clips and the other-rig clips in ../shared."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from stride.io import sample_names, sample_path

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
"""The shared folder beside the repository (``../shared``)."""
OTHER_RIGS = SHARED / "data" / "other-rigs"


def _need_shared(path: Path, present: bool, message: str) -> Path:
    """``path`` when ``present``; otherwise skips the test, or fails it on CI (which has ../shared)."""
    if not present:
        if os.environ.get("CI", "").lower() not in ("", "0", "false"):
            pytest.fail(message)
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def other_rigs() -> Path:
    """``../shared/data/other-rigs``; skips the test when it is missing, fails it on CI."""
    return _need_shared(OTHER_RIGS, OTHER_RIGS.is_dir(),
                        "../shared/data/other-rigs not found: these tests need the shared data beside the repo")


@pytest.fixture(scope="session")
def fbx_dir() -> Path:
    """``../shared/data/fbx`` (6 binary FBX CMU clips); skips the test when it is missing, fails it on CI."""
    folder = SHARED / "data" / "fbx"
    return _need_shared(folder, folder.is_dir() and any(folder.glob("*.fbx")),
                        "../shared/data/fbx not found: these tests need the shared FBX clips beside the repo")


LAFAN1_GROUND = ("ground1_subject4.bvh", "ground1_subject5.bvh")
"""Two full LAFAN1 takes of crawling, rolling and lying on the floor (Y up, 30 fps, ~3 min each)."""


@pytest.fixture(scope="session")
def lafan1_ground(tmp_path_factory) -> dict[str, Path]:
    """:data:`LAFAN1_GROUND`, taken out of ``../shared/data/more-rigs.tar.xz`` (about 7 s); skips the
    test when the archive is missing, fails it on CI."""
    import tarfile

    archive = SHARED / "data" / "more-rigs.tar.xz"
    _need_shared(archive, archive.is_file(),
                 "../shared/data/more-rigs.tar.xz not found: these tests need the shared data beside the repo")
    out = tmp_path_factory.mktemp("lafan1")
    wanted = {f"more-rigs/lafan1/{name}" for name in LAFAN1_GROUND}
    with tarfile.open(archive) as tar:
        for member in tar:  # read the stream only as far as the two takes
            if member.name in wanted:
                wanted.discard(member.name)
                member.name = Path(member.name).name
                tar.extract(member, out, filter="data")
                if not wanted:
                    break
    if wanted:
        pytest.fail(f"{archive}: {sorted(wanted)} not in the archive")
    return {name: out / name for name in LAFAN1_GROUND}


@pytest.fixture(scope="session")
def samples() -> dict[str, Path]:
    """Bundled sample clips: name (e.g. ``"bandai_walk"``) -> path."""
    return {name: sample_path(name) for name in sample_names()}


def scaled_motion(m, s: float):
    """The same clip with every length (offsets, End Sites, position channels) multiplied by ``s``."""
    from stride.skeleton.rigs import scale_bones

    return scale_bones(m, [""], s)


def tiny_network_checkpoint(path):
    """A small deterministic u-net checkpoint with plausible output scales (pipeline tests)."""
    import numpy as np
    import torch

    from stride.nn.model import Network, save_checkpoint

    torch.manual_seed(0)
    net = Network("unet", {"width": 8, "kernel": 5, "window": 64, "fps": 100.0, "target": "cm",
                           "vertical": "absolute"})
    # ~1 cm/frame forward at leg 80 cm, height ~1.1 leg
    net.set_normalisation(np.zeros(57), np.full(57, 0.3), [0.012, 0.0, 1.1], [0.004, 0.002, 0.02])
    return save_checkpoint(path, net)


def pytest_terminal_summary(terminalreporter):
    """End the run by saying how many tests skipped and why (only ../shared may be missing)."""
    skipped = terminalreporter.stats.get("skipped", [])
    if not skipped:
        return
    reasons: dict[str, int] = {}
    for report in skipped:
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        reason = reason.removeprefix("Skipped: ")
        reasons[reason] = reasons.get(reason, 0) + 1
    terminalreporter.section("skipped")
    for reason, n in sorted(reasons.items(), key=lambda kv: -kv[1]):
        terminalreporter.write_line(f"{n} test{'s' if n > 1 else ''} skipped: {reason}")
