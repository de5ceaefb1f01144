"""glTF 2.0 input (stride.io.gltf.read_gltf): stride's own .glb read back gives the clip it was
written from (canonical joints, mapping), a glTF built by hand gives the values its samplers
(STEP, LINEAR, CUBICSPLINE, sparse, a matrix node) say, the command line takes .glb input, and
bad files give one clear error naming the file."""
from __future__ import annotations

import base64

import numpy as np
import pytest

from stride.cli import main
from stride.features import load_clip
from stride.geometry import quat_to_matrix
from stride.io import MOTION_SUFFIXES, BVHError, read_bvh, read_motion
from stride.io.gltf import GLTFError, GLTFMotion, keyframe_rate, read_gltf, write_glb
from stride.skeleton import map_rig

ROUND_TRIP_CM = 0.01
"""Canonical joints of a clip and of its .glb read back: float32 in the file, and the frame rate
rounded to the common one (Bandai's 0.033333 s frames are sampled at exactly 1/30 s)."""


def _round_trip(motion, tmp_path):
    clip = load_clip(motion, fps=None)
    path = write_glb(motion, tmp_path / "x.glb", scale_cm=clip.scale_cm, up=clip.up)
    back = read_gltf(path)
    return clip, back


def _assert_same_clip(motion, back):
    for fps in (None, 100.0):  # the file's rate, and stride's working rate after resampling
        a, b = load_clip(motion, fps=fps), load_clip(back, fps=fps)
        assert a.n_frames == b.n_frames
        assert a.fps == pytest.approx(b.fps, rel=1e-4)
        assert np.abs(a.joints - b.joints).max() < ROUND_TRIP_CM
    assert map_rig(back).joints == map_rig(motion).joints


def test_round_trip_of_a_bundled_bvh_clip(samples, tmp_path):
    walk = read_bvh(samples["bandai_walk"])
    clip, back = _round_trip(walk, tmp_path)
    assert isinstance(back, GLTFMotion) and isinstance(back, type(walk))
    assert back.n_frames == walk.n_frames == 180 and back.fps == 30.0
    assert back.joint_names == walk.joint_names and sorted(back.end_sites) == sorted(walk.end_sites)
    assert back.units == "m" and back.up_axis == "y"
    assert back.units_for(clip.leg / 100.0) == "m" and back.units_for(clip.leg) is None
    assert load_clip(back).units == "m" and load_clip(back).up_from == "stated by the file"
    _assert_same_clip(walk, back)


@pytest.mark.parametrize("frame_time, fps, frames", [(0.033333, 30.0, 180), (1 / 30.2, 30.0, 179),
                                                     (1 / 59.95, 60.0, 180), (1 / 90.0, 90.0, 180)])
def test_frame_rate_and_count(samples, tmp_path, frame_time, fps, frames):
    """A rate within 1 % of a common one is taken for it, the clip's duration kept (180 frames at
    30.2 fps are 179 at 30); other rates are kept (to float32's precision of the key times)."""
    from dataclasses import replace

    walk = replace(read_bvh(samples["bandai_walk"]), frame_time=frame_time)
    back = read_gltf(write_glb(walk, tmp_path / "x.glb"))
    assert back.fps == pytest.approx(fps, rel=1e-5) and back.n_frames == frames


def test_round_trip_of_an_fbx_clip(fbx_dir, tmp_path):
    from stride.io.fbx import read_fbx

    m = read_fbx(sorted(fbx_dir.glob("*.fbx"))[3])  # cmu_09_11: 120 fps, 17 times human size in cm
    clip, back = _round_trip(m, tmp_path)
    assert clip.units == "mm" and back.fps == 120.0 and back.n_frames == m.n_frames
    assert back.joint_names == m.joint_names
    _assert_same_clip(m, back)


# --------------------------------------------------------------------- a glTF built by hand
FPS = 60.0
K = 9  # the hips' translation: a LINEAR key on every 1/60 s, 0 .. 8/60
STEP_T, STEP_DEG = [0.0, 3 / FPS, 6 / FPS], [0.0, 30.0, 60.0]  # hips rotation about Y
CUBIC_T = [0.0, 8 / FPS]  # spine translation and rotation: one Hermite segment
SPINE_P, SPINE_OUT, SPINE_IN = [[0, 0.1, 0], [0, 0.3, 0]], [0.6, 0.0, 0.0], [0.0, 0.0, 0.3]  # m, m/s
SPINE_DEG = [0.0, 40.0]  # about X, zero tangents
SPARSE = (4, [0.5, 1.0, 0.25])  # the hips' key 4 replaced through a sparse accessor
ARM_MATRIX = np.array([[0, -2, 0, 0.2], [2, 0, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1.0]])  # 90° about Z, scale 2


def _quat(axis: int, deg: float) -> list[float]:
    q = [0.0, 0.0, 0.0, np.cos(np.radians(deg) / 2)]
    q[axis] = np.sin(np.radians(deg) / 2)
    return q


def _hips_keys() -> np.ndarray:
    keys = np.array([[0.01 * k, 0.9, -0.02 * k] for k in range(K)], dtype=np.float32)
    keys[SPARSE[0]] = SPARSE[1]
    return keys


def build_hand_made(container: str, folder):
    """A skin-less glTF (as VRM Animation files are): hips (LINEAR translation with a sparse
    key, STEP rotation), spine (CUBICSPLINE translation and rotation) with a head leaf, an arm
    given by a rest ``matrix`` with a hand leaf, a mesh node with morph weights animated."""
    import pygltflib as pg

    gltf = pg.GLTF2(asset=pg.Asset(version="2.0", generator="stride tests"))
    blob = bytearray()

    def add(array, kind, sparse=None):
        array = np.ascontiguousarray(array, dtype=np.float32)
        view = len(gltf.bufferViews)
        gltf.bufferViews.append(pg.BufferView(buffer=0, byteOffset=len(blob), byteLength=array.nbytes))
        blob.extend(array.tobytes())
        acc = pg.Accessor(bufferView=view, componentType=5126, count=len(array), type=kind)
        if sparse is not None:
            idx, values = np.array([sparse[0]], dtype=np.uint16), np.array([sparse[1]], dtype=np.float32)
            gltf.bufferViews.append(pg.BufferView(buffer=0, byteOffset=len(blob), byteLength=4))
            blob.extend(idx.tobytes() + b"\0\0")
            gltf.bufferViews.append(pg.BufferView(buffer=0, byteOffset=len(blob), byteLength=values.nbytes))
            blob.extend(values.tobytes())
            acc.sparse = pg.Sparse(count=1, indices=pg.AccessorSparseIndices(bufferView=view + 1, componentType=5123),
                                   values=pg.AccessorSparseValues(bufferView=view + 2))
        gltf.accessors.append(acc)
        return len(gltf.accessors) - 1

    base = np.array([[0.01 * k, 0.9, -0.02 * k] for k in range(K)])  # key 4 comes from the sparse accessor
    gltf.nodes = [pg.Node(name="hips", translation=[0.0, 0.9, 0.0], children=[1, 3, 5]),
                  pg.Node(name="spine", translation=SPINE_P[0], children=[2]),
                  pg.Node(name="head", translation=[0.0, 0.2, 0.0]),
                  pg.Node(name="arm", matrix=ARM_MATRIX.T.reshape(-1).tolist(), children=[4]),
                  pg.Node(name="hand", translation=[0.1, 0.0, 0.0]),
                  pg.Node(name="body", mesh=0)]
    gltf.meshes = [pg.Mesh(primitives=[pg.Primitive(attributes=pg.Attributes(POSITION=add(np.eye(3), "VEC3")))],
                           weights=[0.0])]
    gltf.scenes, gltf.scene = [pg.Scene(nodes=[0])], 0
    cubic_p = [SPINE_P[0], SPINE_P[0], SPINE_OUT, SPINE_IN, SPINE_P[1], SPINE_P[1]]  # (in, value, out) per key
    zero = [0.0] * 4
    cubic_q = [zero, _quat(0, SPINE_DEG[0]), zero, zero, _quat(0, SPINE_DEG[1]), zero]
    samplers = [(add(np.arange(K) / FPS, "SCALAR"), add(base, "VEC3", SPARSE), "LINEAR", 0, "translation"),
                (add(STEP_T, "SCALAR"), add([_quat(1, d) for d in STEP_DEG], "VEC4"), "STEP", 0, "rotation"),
                (add(CUBIC_T, "SCALAR"), add(cubic_p, "VEC3"), "CUBICSPLINE", 1, "translation"),
                (add(CUBIC_T, "SCALAR"), add(cubic_q, "VEC4"), "CUBICSPLINE", 1, "rotation"),
                (add(CUBIC_T, "SCALAR"), add([[0.0], [1.0]], "SCALAR"), "LINEAR", 5, "weights")]
    anim = pg.Animation(name="hand made")
    for inp, out, interp, node, path in samplers:
        anim.samplers.append(pg.AnimationSampler(input=inp, output=out, interpolation=interp))
        anim.channels.append(pg.AnimationChannel(sampler=len(anim.samplers) - 1,
                                                 target=pg.AnimationChannelTarget(node=node, path=path)))
    gltf.animations = [anim]
    gltf.buffers = [pg.Buffer(byteLength=len(blob))]
    if container == "vrma":
        gltf.set_binary_blob(bytes(blob))
        path = folder / "hand.vrma"
        gltf.save_binary(str(path))
    else:
        path = folder / "hand.gltf"
        if container == "data-uri":
            gltf.buffers[0].uri = "data:application/gltf-buffer;base64," + base64.b64encode(bytes(blob)).decode()
        else:
            (folder / "hand data.bin").write_bytes(bytes(blob))
            gltf.buffers[0].uri = "hand%20data.bin"
        path.write_text(gltf.to_json())
    return path


def _rot_y(deg):
    return quat_to_matrix(np.array(_quat(1, deg)))


def expected_world(k: int) -> dict[str, np.ndarray]:
    """World positions (m) of every node at frame ``k`` (1/60 s), worked out by hand."""
    hips = _hips_keys()[k].astype(np.float64)
    r_hips = _rot_y(STEP_DEG[sum(k / FPS >= t for t in STEP_T) - 1])  # STEP: the last key at or before
    s = k / 8.0  # the spine's one segment, 8/60 s long
    dt = CUBIC_T[1]
    p0, p1 = np.array(SPINE_P, dtype=np.float32).astype(np.float64)
    b0, a1 = np.float32(SPINE_OUT).astype(np.float64), np.float32(SPINE_IN).astype(np.float64)
    spine_t = ((2 * s**3 - 3 * s**2 + 1) * p0 + (s**3 - 2 * s**2 + s) * dt * b0 + (-2 * s**3 + 3 * s**2) * p1
               + (s**3 - s**2) * dt * a1)
    q0, q1 = np.array(_quat(0, SPINE_DEG[0])), np.array(_quat(0, SPINE_DEG[1]))
    q = q0 + (3 * s**2 - 2 * s**3) * (q1 - q0)  # zero tangents
    r_spine = r_hips @ quat_to_matrix(q / np.linalg.norm(q))
    spine = hips + r_hips @ spine_t
    arm = hips + r_hips @ ARM_MATRIX[:3, 3]
    return {"hips": hips, "spine": spine, "head": spine + r_spine @ [0, 0.2, 0], "arm": arm,
            "hand": arm + r_hips @ ARM_MATRIX[:3, :3] @ [0.1, 0, 0]}


@pytest.mark.parametrize("container", ["vrma", "data-uri", "bin-file"])
def test_hand_made_gltf_gives_the_values_its_samplers_say(container, tmp_path):
    m = read_motion(build_hand_made(container, tmp_path))
    assert isinstance(m, GLTFMotion)
    assert m.fps == FPS and m.n_frames == K  # from 0 to the latest key, 8/60 s
    assert m.joint_names == ["hips", "spine", "arm"]  # head and hand: End Sites; body: a mesh
    assert m.end_site_names == {1: "head", 2: "hand"}
    np.testing.assert_allclose(m.end_sites[1], [0, 0.2, 0], atol=1e-7)
    np.testing.assert_allclose(m.end_sites[2], [0.2, 0, 0], atol=1e-7)  # the arm's scale 2 is in it
    assert [len(c) for c in m.channels] == [6, 6, 3]  # hips and spine translate, the arm does not
    assert m.gltf_info["ignored_channels"] == 1 and m.gltf_info["animation"] == "hand made"
    assert m.gltf_info["interpolations"] == ["CUBICSPLINE", "LINEAR", "STEP"]
    g = m.global_positions(include_end_sites=True)
    nodes = m.joint_names + ["head", "hand"]
    for k in range(K):
        ref = expected_world(k)
        np.testing.assert_allclose(g[k], [ref[n] for n in nodes], atol=1e-6, err_msg=f"frame {k}")
    # the channels themselves: STEP holds 0°, 30°, 60° about Y; the spine's Hermite translation
    hips_y = m.channel_values[:, 5]
    np.testing.assert_allclose(hips_y, [0, 0, 0, 30, 30, 30, 60, 60, 60], atol=1e-5)
    np.testing.assert_allclose(m.channel_values[4, 0:3], _hips_keys()[4], atol=1e-7)  # the sparse key
    mid = (0.5 * np.array(SPINE_P[0]) + 0.125 * CUBIC_T[1] * np.array(SPINE_OUT) + 0.5 * np.array(SPINE_P[1])
           - 0.125 * CUBIC_T[1] * np.array(SPINE_IN))  # frame 4 is half way: Hermite weights at s = 1/2
    np.testing.assert_allclose(m.local_positions[4, 1], mid, atol=1e-6)


def test_keyframe_rate():
    assert keyframe_rate(np.arange(10) / 60.0) == 60.0
    assert keyframe_rate(np.arange(10, dtype=np.float32) * np.float32(0.033333)) == 30.0
    assert keyframe_rate(np.r_[np.arange(20) / 24.0, [2.0, 3.0]]) == 24.0  # the most common spacing
    assert keyframe_rate(np.arange(10) / 90.0) == pytest.approx(90.0)  # no common rate within 1 %
    assert keyframe_rate([0.0, 0.5, 1.0]) == 30.0  # keyed by hand: sampled at 30 fps
    assert keyframe_rate([0.0]) is None


# --------------------------------------------------------------------- the command line
@pytest.fixture()
def walk_glb(samples, tmp_path):
    return write_glb(read_bvh(samples["bandai_walk"]), tmp_path / "walk.glb", scale_cm=1.0)


def test_predict_and_inspect_take_glb(walk_glb, tmp_path, capsys):
    assert all(s in MOTION_SUFFIXES for s in (".glb", ".gltf", ".vrma"))
    out = tmp_path / "out"
    assert main(["predict", str(walk_glb), "-o", str(out), "--formats", "bvh,json,glb",
                 "--method", "lowest-joint", "--workers", "1"]) == 0
    assert (out / "walk.bvh").is_file() and (out / "walk.json").is_file()
    assert read_gltf(out / "walk.glb").n_frames == 180  # predicted .glb back in
    assert main(["inspect", str(walk_glb)]) == 0
    text = capsys.readouterr().out
    assert "units" in text and " m\n" in text
    from stride.inspect_clip import inspect_clip

    info = inspect_clip(walk_glb)["gltf"]
    assert (info["fps"], info["animation"], info["skin"], info["interpolations"]) == (30.0, "walk", 0, ["LINEAR"])


def test_predict_refuses_to_overwrite_the_input_glb(walk_glb, capsys):
    before = walk_glb.read_bytes()
    assert main(["predict", str(walk_glb), "-o", str(walk_glb.parent), "--formats", "glb",
                 "--method", "lowest-joint", "--workers", "1"]) == 1
    assert "refusing to overwrite the input" in capsys.readouterr().out
    assert main(["predict", str(walk_glb), "-o", str(walk_glb), "--formats", "bvh", "--method", "lowest-joint",
                 "--workers", "1"]) == 1
    assert walk_glb.read_bytes() == before
    # a refused format stops the file before any of its outputs is written
    assert main(["predict", str(walk_glb), "-o", str(walk_glb.parent), "--formats", "bvh,csv,glb",
                 "--method", "lowest-joint", "--workers", "1"]) == 1
    assert not (walk_glb.parent / "walk.bvh").exists() and not (walk_glb.parent / "walk.csv").exists()
    assert walk_glb.read_bytes() == before


def test_bad_gltf_files_give_one_clear_error(walk_glb, tmp_path, capsys):
    import pygltflib as pg

    raw = walk_glb.read_bytes()
    still = pg.GLTF2().load(str(walk_glb))
    still.animations = []
    still.save_binary(str(tmp_path / "still.glb"))
    cases = {"truncated.glb": raw[: len(raw) // 2], "header.glb": raw[:10], "empty.glb": b"",
             "random.gltf": bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8)),
             "text.gltf": b'{"asset": {"version": "2.0"}, "nodes": [{"children": "x"}]}',
             "old.gltf": b'{"asset": {"version": "1.0"}}', "nonodes.vrma": b'{"asset": {"version": "2.0"}}'}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    expected = {"still.glb": "no animation", "truncated.glb": "truncated", "header.glb": "truncated",
                "empty.glb": "empty", "random.gltf": "not a glTF file", "text.gltf": "corrupt glTF",
                "old.gltf": "glTF 2.0", "nonodes.vrma": "no nodes", "missing.glb": "cannot read"}
    for name, what in expected.items():
        f = tmp_path / name
        with pytest.raises(GLTFError) as e:
            read_motion(f)
        assert str(e.value).startswith(str(f)) and what in str(e.value), str(e.value)
        assert isinstance(e.value, BVHError)
        assert main(["inspect", str(f)]) == 2
        err = capsys.readouterr().err
        assert str(f) in err and "Traceback" not in err


def test_nan_values_are_refused(tmp_path):
    import pygltflib as pg

    path = build_hand_made("vrma", tmp_path)
    gltf = pg.GLTF2().load_binary(str(path))
    blob = bytearray(gltf.binary_blob())
    acc = gltf.accessors[gltf.animations[0].samplers[1].output]  # the STEP rotation
    start = gltf.bufferViews[acc.bufferView].byteOffset
    blob[start:start + 4] = np.float32(np.nan).tobytes()
    gltf.set_binary_blob(bytes(blob))
    gltf.save_binary(str(path))
    with pytest.raises(GLTFError, match="NaN"):
        read_gltf(path)


def test_sizes_beyond_what_a_take_needs_are_refused(tmp_path):
    """An accessor of a billion zeros without data, or one key 100,000 s after the others, would take
    gigabytes: both are refused by name instead of exhausting the memory (found by fuzzing)."""
    import pygltflib as pg

    path = build_hand_made("vrma", tmp_path)
    gltf = pg.GLTF2().load_binary(str(path))
    acc = gltf.accessors[gltf.animations[0].samplers[0].output]
    acc.bufferView, acc.count = None, 10**9
    gltf.save_binary(str(tmp_path / "zeros.vrma"))
    with pytest.raises(GLTFError, match="1,000,000,000 elements without data"):
        read_gltf(tmp_path / "zeros.vrma")
    gltf = pg.GLTF2().load_binary(str(path))
    blob = bytearray(gltf.binary_blob())
    times = gltf.accessors[gltf.animations[0].samplers[0].input]
    view = gltf.bufferViews[times.bufferView]
    last = view.byteOffset + (times.byteOffset or 0) + 4 * (times.count - 1)
    blob[last:last + 4] = np.float32(1e5).tobytes()
    times.max = [1e5]
    gltf.set_binary_blob(bytes(blob))
    gltf.save_binary(str(tmp_path / "long.vrma"))
    with pytest.raises(GLTFError, match="more than stride reads at once"):
        read_gltf(tmp_path / "long.vrma")


def _in_a_scaled_armature(glb, out):
    """``glb`` with its skeleton under a new top node, scaled 0.5 and turned 90° about Y, as
    exporters put an armature (the skeleton keeps its own transforms)."""
    import pygltflib as pg

    gltf = pg.GLTF2().load(str(glb))
    root = gltf.scenes[0].nodes[0]
    gltf.nodes.append(pg.Node(name="Armature", children=[root], scale=[0.5, 0.5, 0.5], rotation=_quat(1, 90.0)))
    gltf.scenes[0].nodes[0] = len(gltf.nodes) - 1
    gltf.save_binary(str(out))
    return out


@pytest.mark.parametrize("armature", [False, True])
def test_predict_writes_the_root_back_into_the_users_gltf(walk_glb, tmp_path, armature):
    """`stride predict take.glb --formats glb` writes the user's own file with its root replaced and its
    feet planted: read back, its pelvis is the prediction's (to 0.01 cm, also under a scaled, turned
    armature node), the legs' local rotations are the foot clean-up's, every other joint's is the
    file's own, and the mesh, skin and material are kept."""
    import pygltflib as pg

    from stride.feet.cleanup import clean_feet
    from stride.prediction.core import apply_to_motion, predict, predict_file

    src = _in_a_scaled_armature(walk_glb, tmp_path / "armature.glb") if armature else walk_glb
    out = tmp_path / "out"
    before = read_gltf(src)
    want = clean_feet(apply_to_motion(predict(before, method="lowest-joint"), before))  # at the file's own frames
    (written,) = predict_file(src, out, ("glb",), method="lowest-joint")
    back = read_gltf(written)
    np.testing.assert_allclose(load_clip(back, fps=None).joints[:, 0], load_clip(want, fps=None).joints[:, 0],
                               atol=0.01)
    pelvis = load_clip(back, fps=None).joints[:, 0]
    assert np.linalg.norm(pelvis[-1, [0, 2]] - pelvis[0, [0, 2]]) > 100.0  # it travels (cm)
    moved = back.channels.index(next(c for c in back.channels if "Xposition" in c))
    mapping = load_clip(before, fps=None).mapping.joints
    legs = [mapping[f"{side}_{j}"] for side in ("left", "right") for j in ("hip", "knee", "ankle")]
    rot = [j for j in range(back.n_joints) if j != moved and j not in legs]
    np.testing.assert_allclose(back.local_rotations[:, rot], before.local_rotations[:, rot], atol=1e-6)
    np.testing.assert_allclose(back.local_rotations[:, legs], want.local_rotations[:, legs], atol=1e-5)
    assert not np.allclose(back.local_rotations[:, legs], before.local_rotations[:, legs], atol=1e-6)
    a, b = pg.GLTF2().load(str(src)), pg.GLTF2().load(str(written))
    assert (len(b.meshes), len(b.skins), len(b.materials), len(b.nodes)) == (len(a.meshes), len(a.skins),
                                                                              len(a.materials), len(a.nodes))
    assert b.nodes[-1].name == a.nodes[-1].name and b.skins[0].joints == a.skins[0].joints


def test_clean_feet_are_written_back_into_the_users_gltf(walk_glb, tmp_path):
    """With `--clean-feet` the leg joints change too; the file written back has them: its joints'
    world positions are those of the cleaned motion (to 0.01 cm)."""
    from stride.feet.cleanup import clean_feet
    from stride.prediction.core import apply_to_motion, predict, predict_file

    before = read_gltf(walk_glb)
    want = clean_feet(apply_to_motion(predict(before, method="lowest-joint"), before))
    (written,) = predict_file(walk_glb, tmp_path / "out", ("glb",), method="lowest-joint", clean_feet=True)
    back = read_gltf(written)
    assert np.abs(back.global_positions() - want.global_positions()).max() < 1e-4  # metres
    assert np.abs(want.global_positions() - apply_to_motion(predict(before, method="lowest-joint"),
                                                             before).global_positions()).max() > 1e-3
