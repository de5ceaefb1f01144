"""glTF 2.0 output (stride.io.gltf): what is read back equals what was written (pygltflib round trip,
the joints' world positions recomputed from the glTF nodes on every frame), the structure viewers
need, and the Khronos glTF validator's verdict (npm package gltf-validator)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from stride import skeleton as sk
from stride.geometry import quat_to_matrix
from stride.io.gltf import read_glb_animation, write_glb
from stride.io import read_bvh

ROOT = Path(__file__).resolve().parents[1]
VALIDATOR_MODULES = Path(os.environ.get("STRIDE_NODE_MODULES", ROOT / ".tools" / "npm" / "node_modules"))
"""Where `npm install --prefix .tools/npm gltf-validator` puts the validator (git-ignored)."""


def _on_ci() -> bool:
    return os.environ.get("CI", "").lower() not in ("", "0", "false")


def glb_world_positions(glb: dict) -> np.ndarray:
    """``(F, N, 3)`` world positions of every node from the glb's node hierarchy and animation."""
    t, r, parents = glb["translation"], glb["rotation"], glb["parents"]
    F, N = t.shape[:2]
    rot = quat_to_matrix(r / np.linalg.norm(r, axis=-1, keepdims=True))
    world_r, world_t = rot.copy(), t.copy()
    for i in range(N):  # pygltflib keeps our order: parents first
        p = parents[i]
        if p >= 0:
            assert p < i
            world_t[:, i] = world_t[:, p] + (world_r[:, p] @ t[:, i, :, None])[..., 0]
            world_r[:, i] = world_r[:, p] @ rot[:, i]
    return world_t


@pytest.fixture(scope="module")
def walk(samples):
    return read_bvh(samples["bandai_walk"])


@pytest.mark.parametrize("up", ["y", "z"])
def test_round_trip_gives_the_motions_world_positions(walk, tmp_path, up):
    path = write_glb(walk, tmp_path / "walk.glb", scale_cm=1.0, up=up)
    glb = read_glb_animation(path)
    assert len(glb["times"]) == walk.n_frames
    np.testing.assert_allclose(glb["times"], np.arange(walk.n_frames) * walk.frame_time, atol=1e-5)
    world = glb_world_positions(glb)
    g = walk.global_positions(include_end_sites=True)
    names = walk.joint_names + [f"{walk.joint_names[j]}_end" for j in sorted(walk.end_sites)]
    got = world[:, [glb["names"].index(n) for n in names]]
    expected = sk.to_canonical(g, 1.0, up) / 100.0  # metres, Y up
    assert np.abs(got - expected).max() < 2e-5  # float32 in the file


def test_structure_viewers_need(walk, tmp_path):
    glb = read_glb_animation(write_glb(walk, tmp_path / "walk.glb"))
    gltf = glb["gltf"]
    assert gltf.asset.version == "2.0" and gltf.scene == 0
    skin = gltf.skins[0]
    assert skin.joints == list(range(walk.n_joints)) and skin.skeleton == 0
    ibm = gltf.accessors[skin.inverseBindMatrices]
    assert (ibm.type, ibm.count) == ("MAT4", walk.n_joints)
    mesh_node = next(n for n in gltf.nodes if n.mesh is not None)
    assert mesh_node.skin == 0 and gltf.nodes.index(mesh_node) in gltf.scenes[0].nodes  # skinned mesh at the root
    prim = gltf.meshes[0].primitives[0]
    pos = gltf.accessors[prim.attributes.POSITION]
    assert pos.min is not None and pos.max is not None  # required by the spec
    anim = gltf.animations[0]
    targets = {(c.target.node, c.target.path) for c in anim.channels}
    assert all((j, "rotation") in targets for j in range(walk.n_joints))
    movers = {j for j, c in enumerate(walk.channels) if "Xposition" in c}
    assert {j for j, p in targets if p == "translation"} == movers | {0}
    times = gltf.accessors[anim.samplers[0].input]
    assert times.min == [0.0] and times.max[0] == pytest.approx((walk.n_frames - 1) * walk.frame_time, rel=1e-6)
    q = glb["rotation"][:, :walk.n_joints]
    assert (np.sum(q[1:] * q[:-1], axis=-1) >= 0).all()  # sign-continuous: no long-way slerps


def test_refuses_to_overwrite_its_input(walk, tmp_path):
    with pytest.raises(FileExistsError):
        write_glb(walk, walk.path)


def _khronos_issues(path) -> dict:
    """The Khronos glTF validator's ``issues`` for ``path`` (skips without the validator; fails on CI)."""
    node = shutil.which("node")
    if node is None or not (VALIDATOR_MODULES / "gltf-validator").is_dir():
        message = (f"the Khronos glTF validator is not installed (node and {VALIDATOR_MODULES}/gltf-validator; "
                   "npm install --prefix .tools/npm gltf-validator@2.0.0-dev.3.10)")
        if _on_ci():
            pytest.fail(message)
        pytest.skip(message)
    env = {**os.environ, "NODE_PATH": str(VALIDATOR_MODULES)}
    out = subprocess.run([node, str(ROOT / "tests" / "gltf_validate.js"), str(path)], capture_output=True, text=True,
                         env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)["issues"]


def test_khronos_validator_finds_no_error_or_warning(walk, tmp_path):
    issues = _khronos_issues(write_glb(walk, tmp_path / "walk.glb"))
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:10]
    # what remains is information only: the End Site nodes are empty leaves
    assert {m["code"] for m in issues["messages"]} <= {"NODE_EMPTY"}


def test_khronos_validator_on_a_users_gltf_written_back(walk, tmp_path):
    """`stride predict take.glb --formats glb --clean-feet` writes a valid file: the samplers it
    replaced are left unused (information only)."""
    from stride.prediction.core import predict_file

    src = write_glb(walk, tmp_path / "walk.glb")
    (written,) = predict_file(src, tmp_path / "out", ("glb",), method="lowest-joint", clean_feet=True)
    issues = _khronos_issues(written)
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:10]
    assert {m["code"] for m in issues["messages"]} <= {"NODE_EMPTY", "UNUSED_OBJECT"}
