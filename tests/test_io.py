"""Tests of stride.io on real motion: the bundled Bandai Namco clips and ../shared/data/other-rigs."""
from __future__ import annotations

import dataclasses
import math
import os

import bvhio
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stride.io import BVHError, read_bvh, sample_names, sample_path, write_bvh

CMU = "cmu-rig_xia_neutral_01_000.bvh"        # 31 joints, 120 Hz, root Z-Y-X, 3 channels elsewhere
NEURON = "perception-neuron_down.bvh"          # 59 joints, 125 Hz, 6 channels everywhere, End Site offsets
WALK_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")


@pytest.fixture(params=["bandai", "cmu", "neuron"])
def rig(request, samples):
    """One clip of each rig."""
    if request.param == "bandai":
        return samples["bandai_walk"]
    return request.getfixturevalue("other_rigs") / {"cmu": CMU, "neuron": NEURON}[request.param]


def bvhio_positions(path, n_frames: int) -> tuple[list[str], np.ndarray]:
    """Joint names and ``(F, J, 3)`` world positions computed by the independent bvhio package.

    bvhio computes in float32 (PyGLM), so it agrees with float64 forward kinematics to about
    1e-4 file units on clips that travel ~500 cm from the origin.  Like the BVH format (and
    stride.io), it lets position channels on any joint replace that joint's OFFSET; Bandai and
    Perception Neuron clips have position channels on every joint.
    """
    root = bvhio.readAsHierarchy(str(path))
    joints = [joint for joint, _, _ in root.layout()]
    out = np.empty((n_frames, len(joints), 3))
    for f in range(n_frames):
        root.loadPose(f)
        out[f] = [tuple(joint.PositionWorld) for joint in joints]
    return [joint.Name for joint in joints], out


def rotation_columns(m) -> np.ndarray:
    return np.array([k for k, c in enumerate(c for chans in m.channels for c in chans) if c.endswith("rotation")])


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) between rotations given as quaternions ``(..., 4)``."""
    return 2 * np.arccos(np.clip(np.abs(np.sum(a * b, axis=-1)), 0.0, 1.0))


# ------------------------------------------------------------------ reading
def test_reads_bandai_sample(samples):
    m = read_bvh(samples["bandai_walk"])
    assert (m.n_frames, m.n_joints, m.channel_values.shape) == (180, 22, (180, 132))
    assert m.joint_names[:3] == ["joint_Root", "Hips", "Spine"]
    assert m.parents.dtype == np.int64 and m.parents[0] == -1 and (m.parents[1:] < np.arange(1, 22)).all()
    assert m.channels == [WALK_CHANNELS] * 22
    assert m.frame_time == 0.0333333 and m.fps == pytest.approx(30, abs=1e-3)
    np.testing.assert_array_equal(m.offsets[1], [-0.726466, 93.3139, -2.00062])
    assert sorted(m.joint_names[j] for j in m.end_sites) == ["Hand_L", "Hand_R", "Head", "Toes_L", "Toes_R"]
    assert m.path == str(samples["bandai_walk"])
    # Position channels replace the OFFSET: Hips' local translation is its channels, not offset + channels.
    np.testing.assert_array_equal(m.local_positions[:, 1], m.channel_values[:, 6:9])
    np.testing.assert_array_equal(m.root_positions, m.channel_values[:, 0:3])
    assert m.global_positions(include_end_sites=True).shape == (180, 27, 3)
    assert m.local_rotations.shape == m.global_rotations().shape == (180, 22, 4)


def test_all_samples_are_listed(samples):
    assert set(samples) == {"bandai_walk", "bandai_run", "bandai_wave"} == set(sample_names())
    assert sample_path("bandai_run.bvh") == samples["bandai_run"]
    with pytest.raises(FileNotFoundError, match="bandai_run, bandai_walk, bandai_wave"):
        sample_path("bandai_jump")
    assert sum(p.stat().st_size for p in samples.values()) < 1.5e6


def test_forward_kinematics_matches_bvhio(rig):
    m = read_bvh(rig)
    names, expected = bvhio_positions(rig, m.n_frames)
    assert names == m.joint_names
    np.testing.assert_allclose(m.global_positions(), expected, atol=1e-3, rtol=0)


def test_rotation_channels_are_intrinsic_in_listed_order(other_rigs):
    m = read_bvh(other_rigs / CMU)
    j = m.joint_names.index("LeftUpLeg")
    assert m.channels[j] == ("Zrotation", "Yrotation", "Xrotation")
    start = sum(map(len, m.channels[:j]))
    z, y, x = np.radians(m.channel_values[:, start:start + 3]).T

    def about(axis: int, angle: np.ndarray) -> np.ndarray:
        return Rotation.from_rotvec(np.outer(angle, np.eye(3)[axis])).as_matrix()

    expected = about(2, z) @ about(1, y) @ about(0, x)
    np.testing.assert_allclose(Rotation.from_quat(m.local_rotations[:, j]).as_matrix(), expected, atol=1e-12)
    # Joints without position channels are translated by their OFFSET.
    np.testing.assert_array_equal(m.local_positions[:, j], np.broadcast_to(m.offsets[j], (m.n_frames, 3)))


def test_end_sites_move_like_joints(other_rigs, tmp_path):
    """Turning every End Site into a channel-less joint must put it where the End Site was."""
    src = other_rigs / NEURON
    m = read_bvh(src)
    lines = src.read_text().split("\n")
    sites = [i for i, line in enumerate(lines) if line.strip() == "End Site"]
    for k, i in enumerate(sites):
        lines[i] = lines[i].replace("End Site", f"JOINT Site{k}")
    (tmp_path / "sites_as_joints.bvh").write_text("\n".join(lines))
    as_joints = read_bvh(tmp_path / "sites_as_joints.bvh")
    sites = [as_joints.joint_names.index(f"Site{k}") for k in range(len(m.end_sites))]
    expected = as_joints.global_positions()[:, sites]
    np.testing.assert_allclose(m.global_positions(include_end_sites=True)[:, m.n_joints:], expected, atol=1e-9)
    ends = m.end_site_positions()
    assert list(ends) == sorted(m.end_sites)
    np.testing.assert_allclose(np.stack(list(ends.values()), axis=1), expected, atol=1e-9)


def test_channel_subsets(samples, tmp_path):
    """Root with 2 of its channels, Hips with 6, the rest with rotations only (from a real clip)."""
    src = samples["bandai_walk"]
    m = read_bvh(src)
    lines = src.read_text().split("\n")
    keep, j = [], 0
    for i, line in enumerate(lines):
        if line.strip().startswith("CHANNELS"):
            chans = line.split()[2:]
            kept = ["Zposition", "Xrotation"] if j == 0 else chans if j == 1 else chans[3:]
            keep += [6 * j + chans.index(c) for c in kept]
            lines[i] = f"{line.split('CHANNELS')[0]}CHANNELS {len(kept)} {' '.join(kept)}"
            j += 1
    start = lines.index("MOTION") + 3
    lines[start:] = [" ".join(map(repr, row)) for row in m.channel_values[:, keep].tolist()] + [""]
    path = tmp_path / "subset.bvh"
    path.write_text("\n".join(lines))
    sub = read_bvh(path)
    assert sub.channels[0] == ("Zposition", "Xrotation") and sub.channels[2] == WALK_CHANNELS[3:]
    # joint_Root's channels are all 0 and the dropped position channels equal the offsets to 1e-5.
    np.testing.assert_allclose(sub.global_positions(), m.global_positions(), atol=1e-4, rtol=0)
    np.testing.assert_allclose(sub.global_positions(), bvhio_positions(path, m.n_frames)[1], atol=1e-3, rtol=0)


# ------------------------------------------------------------------ writing
def assert_same_motion(a, b) -> None:
    assert a.joint_names == b.joint_names and a.channels == b.channels and a.frame_time == b.frame_time
    np.testing.assert_array_equal(a.parents, b.parents)
    np.testing.assert_array_equal(a.offsets, b.offsets)
    assert list(a.end_sites) == list(b.end_sites)
    for j in a.end_sites:
        np.testing.assert_array_equal(a.end_sites[j], b.end_sites[j])
    assert a.channel_values.shape == b.channel_values.shape
    assert a.channel_values.tobytes() == b.channel_values.tobytes()  # bit-identical


def test_round_trip_is_exact(rig, tmp_path):
    m = read_bvh(rig)
    write_bvh(m, tmp_path / "copy.bvh")
    back = read_bvh(tmp_path / "copy.bvh")
    assert_same_motion(back, m)
    assert back.path == str(tmp_path / "copy.bvh")


def test_with_root_positions_round_trip(rig, tmp_path):
    m = read_bvh(rig)
    new_root = m.global_positions()[::-1, 1]  # a real path: the second joint's track, reversed in time
    moved = m.with_root_positions(new_root)
    write_bvh(moved, tmp_path / "moved.bvh")
    back = read_bvh(tmp_path / "moved.bvh")
    np.testing.assert_array_equal(back.root_positions, new_root)
    root_cols = [k for k, c in enumerate(m.channels[0]) if c.endswith("position")]
    others = np.setdiff1d(np.arange(m.channel_values.shape[1]), root_cols)
    assert back.channel_values[:, others].tobytes() == m.channel_values[:, others].tobytes()
    with pytest.raises(ValueError, match="shape"):
        m.with_root_positions(new_root[1:])


def test_with_local_rotations_keeps_the_pose(rig):
    m = read_bvh(rig)
    q = m.local_rotations
    new = m.with_local_rotations(q)
    np.testing.assert_allclose(quat_angle(new.local_rotations, q), 0, atol=1e-7)
    np.testing.assert_allclose(new.global_positions(), m.global_positions(), atol=1e-9, rtol=0)
    rot = rotation_columns(m)
    assert np.abs(np.diff(new.channel_values[:, rot], axis=0)).max() < 180  # unwrapped
    pos = np.setdiff1d(np.arange(m.channel_values.shape[1]), rot)
    assert new.channel_values[:, pos].tobytes() == m.channel_values[:, pos].tobytes()


def test_zero_and_one_frame_motions(samples, tmp_path):
    text = samples["bandai_walk"].read_text()
    path = tmp_path / "no_frames.bvh"
    path.write_text(text.split("Frames:")[0] + "Frames: 0\nFrame Time: 0.0333333\n")
    m = read_bvh(path)
    assert m.channel_values.shape == (0, 132)
    assert m.global_positions(include_end_sites=True).shape == (0, 27, 3)
    assert m.local_rotations.shape == m.global_rotations().shape == (0, 22, 4)
    assert m.with_local_rotations(m.local_rotations).channel_values.shape == (0, 132)
    assert m.resampled(100).n_frames == 0
    write_bvh(m, tmp_path / "copy.bvh")
    assert_same_motion(read_bvh(tmp_path / "copy.bvh"), m)
    one = read_bvh(samples["bandai_walk"]).crop(5, 6)
    up = one.resampled(100)
    assert up.n_frames == 1 and up.fps == 100 and up.channel_values.tobytes() == one.channel_values.tobytes()


def test_crlf_tabs_scientific_notation_and_leading_dots(samples, tmp_path):
    src = samples["bandai_walk"]
    m = read_bvh(src)

    def sci(token: str) -> str:
        return f"{float(token):.16e}"  # 17 significant digits: exact

    def dot(token: str) -> str:  # 0.5 -> .5, -0.000001 -> -.000001
        return token.replace("0.", ".", 1) if token.lstrip("-").startswith("0.") else token

    head, data = src.read_text().split("MOTION\n")
    head = "\n".join(line[:len(line) - len(line.lstrip())] + "\t".join(
        sci(t) if line.strip().startswith("OFFSET") and k else t for k, t in enumerate(line.split()))
        for line in head.split("\n"))
    rows = ["\t".join(sci(t) if k % 2 else dot(t) for k, t in enumerate(line.split()))
            for line in data.split("\n")[2:] if line]
    text = head + "MOTION\nFrames: \t180\nFrame Time:\t.0333333\n" + "\n".join(rows) + "\n"
    assert "e+01" in text and "\t.0" in text and "\t-." in text
    path = tmp_path / "crlf.bvh"
    path.write_bytes(text.replace("\n", "\r\n").encode())
    assert_same_motion(read_bvh(path), m)


# ------------------------------------------------------------ malformed files
# Each edit breaks a copy of bandai_walk.bvh's lines in place and returns the 1-based line the error must name.
def _motion(L: list[str]) -> int:
    return L.index("MOTION")


def _frame(f: int):
    return lambda L: _motion(L) + 3 + f


def _channels_of(joint: str):
    return lambda L: L.index(next(line for line in L if line.split()[-1:] == [joint])) + 3


def _replace(where, text):
    """Replace line ``where(L)`` by ``text`` (or ``text(old line)``); the error is on that line."""
    def edit(L):
        i = where(L)
        L[i] = text(L[i]) if callable(text) else text
        return i + 1
    return edit


def _delete(where):
    """Delete line ``where(L)``; the error is on the line that moves into its place."""
    def edit(L):
        i = where(L)
        del L[i]
        return i + 1
    return edit


def _token(k: int, value: str):
    return lambda line: " ".join(value if n == k else t for n, t in enumerate(line.split()))


def _truncate_mid_frame(L):
    last = _frame(179)(L)
    L[last] = L[last][:len(L[last]) // 2].rsplit(" ", 1)[0]
    del L[last + 1:]
    return last + 1


def _truncate_between_frames(L):
    del L[_frame(178)(L):]
    L.append("")
    return _frame(178)(L) + 1


def _drop_motion_section(L):
    del L[_motion(L):]
    L.append("")
    return len(L)


def _declare_170_frames(L):
    L[_motion(L) + 1] = "Frames:\t170"
    return _frame(170)(L) + 1


def _extra_brace(L):
    L.insert(_motion(L), "}")
    return _motion(L)


def _empty(L):
    L.clear()
    return 1


MALFORMED = {
    "truncated-mid-frame": (_truncate_mid_frame, "frame 179 (counting from 0) has 66 values, expected 132: "
                                                 "the MOTION block is truncated"),
    "truncated-between-frames": (_truncate_between_frames, "the MOTION block is truncated: it ends after 178 "
                                                           "frames, frame 178 of the 180 declared at line"),
    "short-frame": (_replace(_frame(50), lambda line: line.rsplit(" ", 1)[0]),
                    "frame 50 (counting from 0) has 131 values, expected 132"),
    "too-many-frames": (_declare_170_frames, "more frames than the 170 declared at line"),
    "channel-count": (_replace(_channels_of("Spine"), "CHANNELS 5 " + " ".join(WALK_CHANNELS)),
                      "CHANNELS of joint 'Spine' declares 5 channels but lists 6"),
    "unknown-channel": (_replace(_channels_of("Hips"), lambda line: line.replace("Yrotation", "Wrotation")),
                        "unknown channel 'Wrotation' in joint 'Hips'"),
    "nan": (_replace(_frame(10), _token(7, "nan")), "non-finite value 'nan' in frame 10 (counting from 0), value 8"),
    "inf": (_replace(_frame(11), _token(40, "-inf")), "non-finite value '-inf' in frame 11"),
    "non-numeric": (_replace(_frame(20), _token(3, "1.5x")), "expected a number in frame 20 (counting from 0), "
                                                             "found '1.5x'"),
    "bad-offset": (_replace(lambda L: _channels_of("Chest")(L) - 1, "OFFSET 8.98455 -0.406207"),
                   "expected 3 numbers after OFFSET of joint 'Chest', found 2"),
    "missing-hierarchy": (_delete(lambda L: 0), "missing HIERARCHY: expected 'HIERARCHY' at the start of the "
                                                "file, found 'ROOT'"),
    "missing-motion-keyword": (_delete(_motion), "expected 'MOTION' after the root joint closed, found 'Frames:'"),
    "missing-motion-section": (_drop_motion_section, "missing MOTION section: expected a 'MOTION' line"),
    "missing-closing-brace": (_delete(lambda L: _motion(L) - 1), "expected '}' to close joint 'joint_Root' "
                                                                 "(opened at line 3), found 'MOTION'"),
    "extra-closing-brace": (_extra_brace,
                            "expected 'MOTION' after the root joint closed, found '}'"),
    "missing-frames": (_delete(lambda L: _motion(L) + 1), "expected 'Frames: <count>' after MOTION, found "
                                                          "'Frame Time:"),
    "invalid-frames": (_replace(lambda L: _motion(L) + 1, "Frames: -3"),
                       "Frames must be a non-negative integer, found '-3'"),
    "missing-frame-time": (_delete(lambda L: _motion(L) + 2), "expected 'Frame Time: <seconds>' after Frames, "
                                                              "found '0.000000 "),
    "invalid-frame-time": (_replace(lambda L: _motion(L) + 2, "Frame Time:\t0"),
                           "Frame Time must be a positive number of seconds, found '0'"),
    "empty-file": (_empty, "expected 'HIERARCHY' (the file is empty), found end of file"),
}


@pytest.mark.parametrize("case", MALFORMED)
def test_malformed_file_names_file_and_line(case, samples, tmp_path):
    lines = samples["bandai_walk"].read_text().split("\n")
    edit, problem = MALFORMED[case]
    line = edit(lines)
    path = tmp_path / f"bad_{case}.bvh"
    path.write_text("\n".join(lines))
    with pytest.raises(BVHError) as caught:
        read_bvh(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: line {line}: "), message
    assert problem in message, message
    assert caught.value.line == line and caught.value.path == str(path)


def test_unreadable_file(tmp_path):
    with pytest.raises(BVHError, match=r"missing\.bvh: cannot read the file"):
        read_bvh(tmp_path / "missing.bvh")
    with pytest.raises(BVHError, match="cannot read the file"):
        read_bvh(tmp_path)


# ------------------------------------------------------------------ resampling
def test_resample_30_to_100_hz(samples):
    # The file says 0.0333333 s, 1/30 rounded; with exactly 1/30 s every third frame falls on the 100 Hz grid.
    m = dataclasses.replace(read_bvh(samples["bandai_walk"]), frame_time=1 / 30)
    r = m.resampled(100)
    assert r.n_frames == math.floor(179 / 30 * 100) + 1 == 597 and r.fps == 100 and r.path == m.path
    q, rq = m.local_rotations, r.local_rotations
    np.testing.assert_allclose(quat_angle(rq[0:597:10], q[0:180:3]), 0, atol=1e-6)
    # Between samples the rotation moves along the shortest arc, at constant speed.
    t = np.arange(r.n_frames) / 100
    i = np.minimum((t * 30).astype(int), 178)
    w = t * 30 - i
    np.testing.assert_allclose(quat_angle(q[i], rq), w[:, None] * quat_angle(q[i], q[i + 1]), atol=1e-6)
    np.testing.assert_allclose(quat_angle(q[i], rq) + quat_angle(rq, q[i + 1]), quat_angle(q[i], q[i + 1]),
                               atol=1e-6)
    # Position channels interpolate linearly.
    pos = np.setdiff1d(np.arange(132), rotation_columns(m))
    expected = np.stack([np.interp(t, np.arange(180) / 30, m.channel_values[:, k]) for k in pos], axis=1)
    np.testing.assert_allclose(r.channel_values[:, pos], expected, atol=1e-9)
    assert np.abs(np.diff(r.channel_values[:, rotation_columns(m)], axis=0)).max() < 180


def test_resample_120_to_100_hz(other_rigs):
    # The file says 0.008333 s, 1/120 rounded; with exactly 1/120 s the grids meet every 0.05 s.
    m = dataclasses.replace(read_bvh(other_rigs / CMU), frame_time=1 / 120)
    r = m.resampled(100)
    assert r.n_frames == math.floor((m.n_frames - 1) / 120 * 100) + 1
    n = (r.n_frames - 1) // 5 + 1
    np.testing.assert_allclose(r.global_positions()[::5][:n], m.global_positions()[::6][:n], atol=1e-6, rtol=0)


@pytest.mark.parametrize("rate", [24, 30, 60, 120, 125, 240])
def test_resample_from_any_rate(samples, rate):
    m = dataclasses.replace(read_bvh(samples["bandai_run"]), frame_time=1 / rate)
    r = m.resampled(100)
    assert r.n_frames == math.floor((m.n_frames - 1) / rate * 100 + 1e-9) + 1
    np.testing.assert_allclose(r.global_positions()[0], m.global_positions()[0], atol=1e-9)
    g = r.global_positions()
    assert np.isfinite(g).all() and r.channel_values.shape == (r.n_frames, 132)


def test_crop(samples):
    m = read_bvh(samples["bandai_wave"])
    c = m.crop(10, 40)
    assert c.n_frames == 30 and c.path == m.path
    assert c.channel_values.tobytes() == m.channel_values[10:40].tobytes()


# ------------------------------------------------------------- write safety
def test_write_refuses_to_overwrite_the_input(samples, tmp_path):
    path = tmp_path / "walk.bvh"
    path.write_bytes(samples["bandai_walk"].read_bytes())
    m = read_bvh(path)
    for target in (path, tmp_path / "." / "walk.bvh"):
        with pytest.raises(BVHError, match="refusing to overwrite the file this motion was read from"):
            write_bvh(m.crop(0, 10), target)
    assert path.read_bytes() == samples["bandai_walk"].read_bytes()


def test_write_is_atomic(samples, tmp_path, monkeypatch):
    m = read_bvh(samples["bandai_walk"])
    target = tmp_path / "out.bvh"
    target.write_text("previous content")

    def failing_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(BVHError, match="out.bvh: cannot write the file: No space left on device"):
        write_bvh(m, target)
    monkeypatch.undo()
    assert target.read_text() == "previous content" and os.listdir(tmp_path) == ["out.bvh"]

    broken = dataclasses.replace(m, channel_values=np.where(np.arange(132) == 7, np.nan, m.channel_values))
    with pytest.raises(BVHError, match="non-finite"):
        write_bvh(broken, tmp_path / "nan.bvh")
    assert os.listdir(tmp_path) == ["out.bvh"]
    write_bvh(m, target)
    assert os.listdir(tmp_path) == ["out.bvh"] and read_bvh(target).n_frames == 180
