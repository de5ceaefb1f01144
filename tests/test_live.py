"""stride relay / replay over the VMC protocol, on loopback only (127.0.0.1).

A small deterministic network (as in test_reconstruction.py, exported to ONNX beside its
checkpoint like the shipped models) so that the tests check the live pipeline whatever the
shipped weights.  Most relay tests run without a network and on an injected clock: packets go
in through ``VMCRelay.handle_packet(data, t)`` and ``poll(t)``, and forwarded datagrams come out
through the relay's ``sink``, so nothing depends on how fast the machine is.  One test runs the
real sockets on loopback.  Latency is measured by ``stride bench`` / benchmarks/, never asserted.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import socket
import threading
import time

import numpy as np
import pytest
from pythonosc import dispatcher, osc_server
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from scipy.spatial.transform import Rotation

from stride import live
from stride import skeleton as sk
from stride.io import sample_path
from stride.nn.export import export_onnx
from stride.prediction.core import Runner, predict
from stride.prediction.streaming import StreamingPredictor

from conftest import tiny_network_checkpoint

WALK = sample_path("bandai_walk")


@pytest.fixture(scope="module")
def runner(tmp_path_factory):
    path = tiny_network_checkpoint(tmp_path_factory.mktemp("model") / "tiny.pt")
    # like the shipped models: a verified ONNX export beside the checkpoint (Runner then uses ONNX Runtime)
    export_onnx(path, path.with_suffix(".onnx"))
    return Runner(path, threads=1)


class Decoder:
    """Decodes forwarded VMC datagrams into frames, as the receiving app (VSeeFace, Warudo, ...) would."""

    def __init__(self):
        self.frames: list[dict] = []
        self.other: list[tuple] = []
        self._cur: dict = {}
        self.dispatcher = dispatcher.Dispatcher()
        self.dispatcher.map(live.ROOT_ADDRESS, self._root)
        self.dispatcher.map(live.BONE_ADDRESS, self._bone)
        self.dispatcher.map(live.TIME_ADDRESS, self._time)
        self.dispatcher.map(live.OK_ADDRESS, lambda *a: None)
        self.dispatcher.set_default_handler(self._other)

    def feed(self, data: bytes) -> None:
        self.dispatcher.call_handlers_for_packet(data, ("127.0.0.1", 0))

    def _root(self, address, *args):
        self._cur = {"root": args, "bones": [], "extra": []}

    def _bone(self, address, *args):
        self._cur.setdefault("bones", []).append(args)

    def _time(self, address, t):
        self._cur["t"] = t
        self.frames.append(self._cur)
        self._cur = {}

    def _other(self, address, *args):
        (self._cur["extra"] if self._cur else self.other).append((address, args))

    def roots_cm(self) -> np.ndarray:
        """Received root positions, canonical cm."""
        return live.unity_to_canonical(np.array([f["root"][1:4] for f in self.frames]))


class Receiver(Decoder):
    """A python-osc UDP server on loopback standing in for the receiving app."""

    def __init__(self):
        super().__init__()
        self.server = osc_server.BlockingOSCUDPServer(("127.0.0.1", 0), self.dispatcher)
        # room for a burst (a stream's first window releases T - D frames at once)
        self.server.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.address = self.server.server_address
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
        self.thread.start()

    def wait(self, n: int, timeout: float = 60.0) -> None:
        """Until ``n`` frames arrived (the timeout only stops a broken test from hanging)."""
        end = time.monotonic() + timeout
        while len(self.frames) < n and time.monotonic() < end:
            time.sleep(0.01)

    def close(self):
        self.server.shutdown()
        self.server.server_close()


def simulated_relay(runner, delay: int, **kw) -> tuple[live.VMCRelay, Decoder]:
    """A relay whose output goes to a :class:`Decoder` instead of the network."""
    out = Decoder()
    kw.setdefault("status_every", None)
    return live.VMCRelay("127.0.0.1:0", "127.0.0.1:9", runner, delay, sink=out.feed, **kw), out


def feed(relay: live.VMCRelay, packets, hz: float = 100.0, t0: float = 1000.0) -> float:
    """Deliver ``packets`` to the relay at ``hz`` on a simulated clock; returns the last time."""
    t = t0
    for i, data in enumerate(packets):
        t = t0 + i / hz
        relay.handle_packet(data, t)
        relay.poll(t)
    return t


@contextlib.contextmanager
def running(relay: live.VMCRelay):
    th = threading.Thread(target=relay.serve_forever, daemon=True)
    th.start()
    try:
        yield relay
    finally:
        relay.stop()
        th.join(5)
        assert not th.is_alive()


@pytest.fixture
def receiver():
    r = Receiver()
    yield r
    r.close()


def send_paced(sock_send, packets, hz=400.0):
    start = time.perf_counter()
    for i, data in enumerate(packets):
        wait = start + i / hz - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        sock_send(data)


def offline(runner, joints, lumbar, delay):
    est = StreamingPredictor(runner, delay=delay).push_all(joints, lumbar)
    assert [e.frame for e in est] == list(range(len(joints)))
    return np.array([e.pelvis for e in est])


# ----------------------------------------------------------------------------------------
# Conventions and forward kinematics.

def test_unity_conventions():
    # a Unity body facing +Z has its right at +X: in stride's frame its left is at +X
    left_hand_unity = np.array([-0.7, 1.4, 0.0])
    assert live.unity_to_canonical(left_hand_unity)[0] == pytest.approx(70.0)
    p = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_allclose(live.canonical_to_unity(live.unity_to_canonical(p)), p)
    # mirroring X maps R to M R M; the quaternion map (qx, -qy, -qz, qw) does exactly that
    q = Rotation.random(20, random_state=1).as_quat()
    m = np.diag([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(m @ Rotation.from_quat(q).as_matrix() @ m,
                               Rotation.from_quat(live.unity_to_canonical_quat(q)).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(live.quat_matrices(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)
    assert len(live.HUMANOID_BONES) == 55 and len(live.BODY_BONES) == 22


def _bones_of(data: bytes):
    bones, root = {}, None
    for m in OscBundle(data):
        p = m.params
        if m.address == live.BONE_ADDRESS:
            bones[p[0]] = (p[1:4], p[4:8])
        elif m.address == live.ROOT_ADDRESS:
            root = (p[1:4], p[4:8])
    return bones, root


def test_replayed_stream_reconstructs_the_canonical_joints():
    """Position-only stream (identity rotations): FK gives back the clip's canonical joints, spine
    points and lumbar point included (float32 OSC values: ~1e-5 cm)."""
    rep = live.VMCReplayer(WALK, strip_root=True)
    joints, lumbar = rep.canonical_frames()
    for i in (0, 150, rep.n_frames - 1):
        bones, (rp, rq) = _bones_of(rep.bundle(i))
        assert rp == [0.0, 0.0, 0.0] and all(q == [0.0, 0.0, 0.0, 1.0] for _, q in bones.values())
        j, lum, root = live.vmc_to_canonical(bones, rp, rq)
        np.testing.assert_allclose(j, joints[i], atol=1e-4)
        np.testing.assert_allclose(lum, lumbar[i], atol=1e-4)
    # stripping the root only moves the pelvis horizontally onto the origin
    np.testing.assert_allclose(joints[:, 0, [0, 2]], 0.0, atol=1e-9)
    np.testing.assert_allclose(joints - joints[:, :1], rep.clip.joints - rep.clip.joints[:, :1], atol=1e-9)


def test_forward_kinematics_with_rotations():
    """The same body sent with arbitrary local rotations (and a rotated, moved root): FK over the
    rotations reproduces it, i.e. the quaternions are converted consistently with the positions."""
    rep = live.VMCReplayer(WALK)
    bones, (rp, rq) = _bones_of(rep.bundle(200))
    present = set(bones)
    # world positions of the position-only stream (Unity space)
    world = {}
    for b in live.BODY_BONES:
        if b in bones:
            par = live.nearest_present(present, b)
            world[b] = (np.array(rp) if par is None else world[par]) + np.array(bones[b][0])
    rng = np.random.default_rng(3)
    r0 = Rotation.from_rotvec([0.0, 1.2, 0.0]) * Rotation.from_rotvec(rng.normal(size=3) * 0.1)
    p0 = np.array([0.5, 0.02, -1.5])
    moved = {b: p0 + r0.apply(w - np.array(rp)) for b, w in world.items()}
    rot_world, sent = {}, {}
    for b in live.BODY_BONES:
        if b not in bones:
            continue
        par = live.nearest_present(present, b)
        parent_rot, parent_pos = (r0, p0) if par is None else (rot_world[par], moved[par])
        local = Rotation.from_rotvec(rng.normal(size=3))
        rot_world[b] = parent_rot * local
        sent[b] = (parent_rot.inv().apply(moved[b] - parent_pos), local.as_quat())
    j, _, root = live.vmc_to_canonical(sent, p0, r0.as_quat())
    j_plain, _, _ = live.vmc_to_canonical(bones, rp, rq)
    ref = live.unity_to_canonical(p0 + r0.apply(live.canonical_to_unity(j_plain) - np.array(rp)))
    np.testing.assert_allclose(j, ref, atol=1e-4)
    np.testing.assert_allclose(root, live.unity_to_canonical(p0))


def test_missing_optional_bones():
    """No Chest/UpperChest/Neck/Shoulder/Toes: parents fall back to the nearest present ancestor,
    toes are placed ahead of the ankles; missing legs make the frame incomplete."""
    rep = live.VMCReplayer(WALK)
    bones, (rp, rq) = _bones_of(rep.bundle(100))
    full, _, _ = live.vmc_to_canonical(bones, rp, rq)
    # re-express the bones relative to the remaining parents (positions are world offsets here)
    keep = {b: v for b, v in bones.items() if b not in ("Chest", "Neck", "LeftShoulder", "RightShoulder",
                                                         "LeftToes", "RightToes")}
    world, present = {}, set(bones)
    for b in live.BODY_BONES:
        if b in bones:
            par = live.nearest_present(present, b)
            world[b] = (np.array(rp) if par is None else world[par]) + np.array(bones[b][0])
    reduced = {}
    for b in keep:
        par = live.nearest_present(set(keep), b)
        reduced[b] = (world[b] - (np.array(rp) if par is None else world[par]), [0, 0, 0, 1])
    j, _, _ = live.vmc_to_canonical(reduced, rp, rq)
    direct = [i for i in range(20) if i not in (1, 2, 3, 4, sk.LEFT_TOE, sk.RIGHT_TOE)]
    np.testing.assert_allclose(j[direct], full[direct], atol=1e-4)
    for toe, ankle in ((sk.LEFT_TOE, sk.LEFT_ANKLE), (sk.RIGHT_TOE, sk.RIGHT_ANKLE)):
        assert 5.0 < np.linalg.norm(j[toe] - j[ankle]) < 25.0 and j[toe, 1] < j[ankle, 1]
    with pytest.raises(live.IncompleteFrame, match="LeftFoot"):
        live.vmc_to_canonical({b: v for b, v in bones.items() if b != "LeftFoot"}, rp, rq)


# ----------------------------------------------------------------------------------------
# End to end.

@pytest.mark.parametrize("delay", [64, 8])
def test_end_to_end_matches_offline(runner, delay):
    """Replay the walk with its root stripped through the relay (`--no-plant-feet`): every frame comes
    out, with the root of offline streaming prediction (= `stride predict` at D = T) to 1e-3 cm."""
    rep = live.VMCReplayer(WALK, strip_root=True)
    joints, lumbar = rep.canonical_frames()
    packets = [rep.bundle(i) for i in range(rep.n_frames)]
    relay, out = simulated_relay(runner, delay, plant_feet=False)
    feed(relay, packets)
    relay.flush()
    assert len(out.frames) == rep.n_frames == relay.stats["frames_out"]
    assert [f["t"] for f in out.frames] == [np.float32(i / 100) for i in range(rep.n_frames)]
    assert relay.stats["errors"] == 0 and relay.stats["sessions"] == 1
    # the pose is passed through unchanged, the root replaced: pelvis on the estimate
    assert out.frames[10]["bones"] == [tuple(m.params) for m in OscBundle(packets[10])
                                       if m.address == live.BONE_ADDRESS]
    got = out.roots_cm()
    want = offline(runner, joints, lumbar, delay) - joints[:, sk.PELVIS]  # relay sends pelvis - its offset from root
    assert np.abs(got - want).max() < 1e-3
    if delay == runner.window:  # equals offline `predict` (full ensemble) on the clip as sent
        traj = predict(dataclasses.replace(rep.clip, joints=joints, lumbar=lumbar), model=runner, method="unet",
                       step=relay.predictor.stride)
        np.testing.assert_allclose(traj.pelvis - joints[:, sk.PELVIS], want, atol=1e-6)


def _leg_free(data: bytes) -> list:
    """A forwarded datagram's messages other than the six leg bones', as (address, params)."""
    legs = {f"{s}{b}" for s in ("Left", "Right") for b in ("UpperLeg", "LowerLeg", "Foot")}
    return [(m.address, m.params) for m in OscBundle(data)
            if not (m.address == live.BONE_ADDRESS and m.params[0] in legs)]


def test_relay_plants_the_feet(runner):
    """The default relay turns the leg bones so that each ankle lands where the live planter puts it.
    Against `--no-plant-feet` on the same stream: the root and every other message are identical, the
    datagrams keep their size, the bones keep their lengths and the feet their world rotation; the
    ankles reach the planter's targets (to the soft-IK zone); the planted feet slide less."""
    from stride.evaluation.metrics import planted_sliding
    from stride.feet.streaming import SOFT_CM

    rep = live.VMCReplayer(WALK, strip_root=True)
    packets = [rep.bundle(i) for i in range(rep.n_frames)]
    sent, corrections = {}, []
    for plant in (False, True):
        out = []
        relay = live.RelayCore(runner, 16, status_every=None, sink=out.append, plant_feet=plant)
        if plant:  # record the planter's corrections of every forwarded frame
            step = relay.planter.step
            relay.planter.step = lambda j, t: corrections.append(step(j, t)) or corrections[-1]
        feed(relay, packets, t0=0.0)
        relay.flush()
        assert relay.stats["errors"] == 0 and len(out) == rep.n_frames
        sent[plant] = out
    assert [len(d) for d in sent[True]] == [len(d) for d in sent[False]]
    assert all(_leg_free(a) == _leg_free(b) for a, b in zip(sent[False], sent[True]))
    fk = {}
    for plant, out in sent.items():
        frames = [live.parse_packet(d) for d in out]
        fk[plant] = [live.forward_kinematics(v.rows, v.vals, v.root_pos, v.root_quat, rotations=True) for v in frames]
    joints = {p: np.stack([f[0] for f in fk[p]]) for p in fk}
    changed = np.flatnonzero(np.abs(joints[True] - joints[False]).max(axis=(1, 2)) > 1e-3)
    assert len(changed) > rep.n_frames // 4
    for side in ("left", "right"):
        hip, knee, ankle = (sk.JOINT_INDEX[f"{side}_{j}"] for j in ("hip", "knee", "ankle"))
        for a, b in ((hip, knee), (knee, ankle)):
            np.testing.assert_allclose(np.linalg.norm(joints[True][:, a] - joints[True][:, b], axis=1),
                                       np.linalg.norm(joints[False][:, a] - joints[False][:, b], axis=1), atol=1e-4)
        foot = f"{side.title()}Foot"
        np.testing.assert_allclose(np.stack([f[3][foot] for f in fk[True]]),
                                   np.stack([f[3][foot] for f in fk[False]]), atol=1e-5)
    # each ankle lands on its target (float32 on the wire) where the leg reaches it; beyond, the leg is
    # straight (this untrained network's heights are off: the planter pulls some feet down to the floor)
    ankles, hips, knees = ([sk.JOINT_INDEX[f"{s}_{j}"] for s in ("left", "right")] for j in ("ankle", "hip", "knee"))
    target = joints[False][:, ankles] + np.stack(corrections)
    miss = np.linalg.norm(joints[True][:, ankles] - target, axis=-1)
    j = joints[True]
    leg = np.linalg.norm(j[:, hips] - j[:, knees], axis=-1) + np.linalg.norm(j[:, knees] - j[:, ankles], axis=-1)
    reach = np.linalg.norm(target - j[:, hips], axis=-1)
    inside = reach < leg - SOFT_CM  # outside the soft-IK zone
    assert inside.sum() > 400 and miss[inside].max() < 1e-3  # of 1,194 leg-frames
    extension = np.linalg.norm(j[:, ankles] - j[:, hips], axis=-1)  # out of reach: nearly straight
    assert (reach > leg).sum() > 50 and np.all(extension[reach > leg] > leg[reach > leg] - 0.37 * SOFT_CM - 0.01)
    turned = sum(a != b for a, b in zip(sent[False], sent[True]))
    assert relay.stats["legs_turned"] == turned and f"legs turned on {100 * turned / len(out):.0f} %" in relay.status_line()
    feet = list(sk.FEET)
    before, after = planted_sliding(joints[False][:, feet]), planted_sliding(joints[True][:, feet])
    assert after < 0.8 * before, (before, after)
    from stride.cli import build_parser

    assert build_parser().parse_args(["relay"]).plant_feet is True
    assert build_parser().parse_args(["relay", "--no-plant-feet"]).plant_feet is False


def test_a_failure_in_the_feet_still_forwards_the_frame(runner):
    """A bug in the foot planting is counted and logged as an internal error, and every frame still goes
    out with its root replaced (and its legs as sent)."""
    rep = live.VMCReplayer(WALK, strip_root=True)
    packets = [rep.bundle(i) for i in range(100)]
    out = {}
    for broken in (False, True):
        relay, out[broken] = simulated_relay(runner, 16, plant_feet=broken)
        if broken:
            def fail(joints, t):
                raise RuntimeError("a planting bug")
            relay.planter.step = fail
        feed(relay, packets)
        relay.flush()
        assert len(out[broken].frames) == 100
    assert relay.stats["errors"] == 100
    assert [f["root"] for f in out[True].frames] == [f["root"] for f in out[False].frames]
    assert [f["bones"] for f in out[True].frames] == [f["bones"] for f in out[False].frames]


@pytest.mark.parametrize("zero", [["LeftLowerLeg"], ["LeftFoot"], ["LeftLowerLeg", "LeftFoot"]])
def test_moved_legs_with_a_zero_length_bone_stay_finite(zero):
    """A sender whose left thigh or shin has zero length: the planted legs' rotations are finite unit
    quaternions, and a leg without a correction is left out."""
    v = live.parse_packet(live.VMCReplayer(WALK).bundle(5))
    vals = v.vals.copy()
    vals[[v.rows[b] for b in zero], :3] = 0.0
    joints, _, _, rot = live.forward_kinematics(v.rows, vals, v.root_pos, v.root_quat, rotations=True)
    q = live.humanoid.moved_leg_rotations(joints, rot, np.array([[1.0, -2.0, 1.0], [0.0, 0.0, 0.0]]))
    assert sorted(q) == ["LeftFoot", "LeftLowerLeg", "LeftUpperLeg"]
    assert all(np.isfinite(x).all() and abs(np.linalg.norm(x) - 1.0) < 1e-9 for x in q.values())


@pytest.mark.parametrize("tags", ["sfffffff", "sfffdddd", "sffffiff"])
def test_with_bone_rotations_keeps_size_and_every_other_byte(tags):
    """The rotation of one Bone/Pos message is replaced in place: floats stay floats, doubles doubles, the
    message and the datagram keep their size and every other byte; a rotation sent with an integer
    argument cannot be rewritten in place, and the frame is returned unchanged."""
    args = ["LeftFoot", 0.1, -0.4, 0.02, 0.0, 0.0, 0.0, 1.0]
    b = OscBundleBuilder(IMMEDIATELY)
    b.add_content(live.build_message(live.ROOT_ADDRESS, ["root", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]))
    b.add_content(live.build_message(live.BONE_ADDRESS, args, tags))
    b.add_content(live.build_message(live.BONE_ADDRESS, ["Hips", 0.0, 0.9, 0.0, 0.0, 0.0, 0.0, 1.0]))
    data = b.build().dgram
    frame = live.parse_packet(data)
    msgs = {name: frame.messages[i] for name, i in frame.rows.items()}
    q = (0.1, -0.2, 0.3, 0.927)
    out = live.vmc.with_bone_rotations(data, msgs, {"LeftFoot": q})
    if "i" in tags:
        assert out == data
        return
    assert len(out) == len(data)
    new = live.parse_packet(out)
    np.testing.assert_allclose(new.vals[new.rows["LeftFoot"]], [*args[1:4], *q], rtol=1e-7, atol=1e-7)
    old_msg, new_msg = msgs["LeftFoot"].dgram, new.messages[new.rows["LeftFoot"]].dgram
    i = data.find(old_msg)
    assert out[:i] == data[:i] and out[i + len(old_msg):] == data[i + len(old_msg):]
    rot = -16 if tags.endswith("ffff") else -32
    assert new_msg[:rot] == old_msg[:rot] and new_msg[rot:] != old_msg[rot:]


def test_relay_speed_scale_scales_the_forwarded_root(runner):
    """`stride relay --speed-scale 1.1`: every horizontal step of the forwarded pelvis is 1.1 times the
    unscaled relay's; heights are the same."""
    rep = live.VMCReplayer(WALK, strip_root=True)
    packets = [rep.bundle(i) for i in range(rep.n_frames)]
    pelvis = []
    for scale in (1.0, 1.1):
        relay, out = simulated_relay(runner, 16, speed_scale=scale)
        feed(relay, packets)
        relay.flush()
        pelvis.append(out.roots_cm() + rep.canonical_frames()[0][:, sk.PELVIS])
    step = [np.diff(p[:, [0, 2]], axis=0) for p in pelvis]
    np.testing.assert_allclose(step[1], 1.1 * step[0], atol=1e-3)
    np.testing.assert_allclose(pelvis[1][:, 1], pelvis[0][:, 1], atol=1e-6)
    assert np.abs(step[0]).sum() > 100.0  # the walk travels
    from stride.cli import build_parser

    assert build_parser().parse_args(["relay", "--speed-scale", "1.04"]).speed_scale == 1.04


def test_relay_over_udp_on_loopback(runner, receiver):
    """The real sockets: a replayer sends, the relay forwards, a python-osc server receives."""
    rep = live.VMCReplayer(WALK, strip_root=True)
    joints, lumbar = rep.canonical_frames()
    n = 150
    relay = live.VMCRelay("127.0.0.1:0", receiver.address, runner, 8, status_every=None)
    rep.to = relay.listen_address
    with running(relay):
        send_paced(rep.send, [rep.bundle(i) for i in range(n)], hz=100.0)
        receiver.wait(n - 8)  # the last D frames are held until the stream ends
    receiver.wait(n)
    assert [f["t"] for f in receiver.frames] == [np.float32(i / 100) for i in range(n)]
    assert relay.stats["errors"] == 0 and relay.stats["send_errors"] == 0
    want = offline(runner, joints[:n], lumbar[:n], 8) - joints[:n, sk.PELVIS]
    assert np.abs(receiver.roots_cm() - want).max() < 1e-3


def test_resamples_a_60_hz_stream(runner):
    """A 60 Hz sender: the pose is linearly resampled to 100 Hz by the time tags, and each frame
    gets the estimate interpolated at its own time."""
    rep = live.VMCReplayer(WALK, rate=60.0, strip_root=True)
    joints, lumbar = rep.canonical_frames()
    n = rep.n_frames
    relay, receiver = simulated_relay(runner, 16)
    feed(relay, [rep.bundle(i) for i in range(n)], hz=60.0)
    relay.flush()
    assert len(receiver.frames) == n and relay.stats["errors"] == 0
    # reference: the same resampling offline
    t_in = np.array([np.float32(i / 60.0) for i in range(n)], dtype=np.float64)
    k = np.arange(int(np.floor(t_in[-1] * 100 + live.SNAP)) + 1)
    jk = np.stack([np.stack([np.interp(k / 100, t_in, joints[:, a, c]) for c in range(3)], -1) for a in range(20)], 1)
    lk = np.stack([np.interp(k / 100, t_in, lumbar[:, c]) for c in range(3)], -1)
    assert relay.stats["model_frames"] == len(k)
    est = offline(runner, jk, lk, 16)
    x = t_in * 100
    k0 = np.minimum(np.floor(x).astype(int), len(k) - 1)
    k1 = np.minimum(k0 + 1, len(k) - 1)
    w = (x - k0)[:, None]
    pel = est[k0] + w * (est[k1] - est[k0])
    last = x > k[-1]  # past the last model frame: extrapolated by the last step
    pel[last] = est[-1] + (x[last] - k[-1])[:, None] * (est[-1] - est[-2])
    want = pel - joints[:, sk.PELVIS]
    err = np.abs(receiver.roots_cm() - want).max()
    print(f"\n60 Hz: {n} frames -> {len(k)} model frames, max |root - offline| = {err:.2e} cm")
    assert err < 1e-3


# ----------------------------------------------------------------------------------------
# Faults.

def _nan_frame(data: bytes) -> bytes:
    b = OscBundleBuilder(IMMEDIATELY)
    for m in OscBundle(data):
        if m.address == live.BONE_ADDRESS and m.params[0] == "LeftLowerLeg":
            p = m.params
            m = live.build_message(live.BONE_ADDRESS, [p[0], p[1], float("nan"), *p[3:]])
        b.add_content(m)
    return b.build().dgram


def _with_extra_bone(data: bytes) -> bytes:
    b = OscBundleBuilder(IMMEDIATELY)
    for m in OscBundle(data):
        b.add_content(m)
        if m.address == live.ROOT_ADDRESS:
            b.add_content(live.build_message(live.BONE_ADDRESS, ["TailBone", 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 1.0]))
    return b.build().dgram


def _without(data: bytes, bone: str) -> bytes:
    b = OscBundleBuilder(IMMEDIATELY)
    for m in OscBundle(data):
        if not (m.address == live.BONE_ADDRESS and m.params[0] == bone):
            b.add_content(m)
    return b.build().dgram


def test_faults_are_counted_and_well_formed_frames_forwarded(runner):
    rep = live.VMCReplayer(WALK, strip_root=True)
    status = io.StringIO()
    relay, receiver = simulated_relay(runner, 4, max_gap=25, idle_flush=2.0, status_every=0.05,
                                      status_stream=status)
    frame = lambda i, t=None: rep.bundle(i, i / 100 if t is None else t)  # noqa: E731
    sent, expected = [], []

    def good(i, t=None):
        sent.append(frame(i, t))
        expected.append(np.float32(i / 100 if t is None else t))

    for i in range(100):
        good(i)
    sent.append(b"\x00garbage, not OSC at all\x01\x02\x03")               # malformed bytes
    sent.append(frame(100)[:-7])                                           # truncated bundle
    sent.append(_nan_frame(frame(100)))                                    # NaN in a bone
    good(100)
    sent.append(_with_extra_bone(frame(101)))                              # unknown bone: still a frame
    expected.append(np.float32(1.01))
    sent.append(sent[-1])                                                  # duplicate
    good(103)
    sent.append(frame(102))                                                # out of order (late)
    sent.append(live.build_message("/stride/test/hello", [1]).dgram)       # a non-VMC message
    for i in range(104, 150):
        good(i)
    sent.append(_without(frame(150), "LeftFoot"))                          # incomplete frame
    for i in range(200, 300):                                              # a gap of 50 frames
        good(i)
    for i in range(0, 100):                                                # sender restart: time from 0
        good(300 + i, i / 100)
    feed(relay, sent, hz=500.0)
    relay.flush()
    s = relay.stats
    print("\nrelay stats:", {k: v for k, v in s.items() if v})
    assert s["errors"] == 0 and s["send_errors"] == 0
    assert s["malformed"] == 2 and s["nan"] == 1 and s["duplicates"] == 1
    assert s["unknown_bones"] == 2  # the TailBone message, in the frame and in its duplicate
    assert s["late"] == 1 and s["incomplete"] == 1 and s["gaps"] == 1 and s["restarts"] == 1
    assert s["missing"] == 1  # frame 102, which came late; the 50-frame hole is one gap, not 49 missing frames
    assert s["sessions"] == 3 and s["passthrough"] == 1 and s["held"] == 0
    # every well-formed frame forwarded, in order, once
    assert [f["t"] for f in receiver.frames] == expected
    assert s["frames_out"] == len(expected)
    assert receiver.other == [("/stride/test/hello", (1,))]
    assert any(b[0] == "TailBone" for b in receiver.frames[101]["bones"])  # passed through unchanged
    roots = receiver.roots_cm()
    assert np.all(np.isfinite(roots))
    # after the gap and after the restart the trajectory continues from where it was
    i_gap, i_restart = expected.index(np.float32(2.0)), len(expected) - 100
    for i in (i_gap, i_restart):
        jump = np.linalg.norm((roots[i] - roots[i - 1])[[0, 2]])
        assert jump < 5.0, (i, jump)
    lines = status.getvalue().splitlines()
    assert lines and all(line.startswith("stride relay: in ") for line in lines) and "latency" in lines[-1]


def test_reorder_buffer_puts_swapped_frames_back(runner):
    rep = live.VMCReplayer(WALK, strip_root=True)
    relay, receiver = simulated_relay(runner, 4, reorder=1)
    order = list(range(80))
    order[40], order[41] = 41, 40
    feed(relay, [rep.bundle(i) for i in order], hz=500.0)
    relay.flush()
    assert [f["t"] for f in receiver.frames] == [np.float32(i / 100) for i in range(80)]
    assert relay.stats["reordered"] == 1 and relay.stats["late"] == 0


def test_stream_without_time_tags_uses_arrival_times(runner):
    rep = live.VMCReplayer(WALK, strip_root=True)
    relay, receiver = simulated_relay(runner, 4)

    def untimed(i):
        b = OscBundleBuilder(IMMEDIATELY)
        for m in OscBundle(rep.bundle(i)):
            if m.address == live.TIME_ADDRESS:  # keep a tag for the receiver, under another name
                m = live.build_message("/stride/test/frame", [i], "i")
            b.add_content(m)
        return b.build().dgram

    packets = [untimed(i) for i in range(70)]
    last = feed(relay, packets + [packets[-1]], hz=100.0)
    relay.poll(last + 10.0)  # idle: the stream has ended, what it held is forwarded
    assert relay.stats["frames_out"] == 70 and relay.stats["duplicates"] == 1
    assert relay.stats["errors"] == 0


# ----------------------------------------------------------------------------------------
# Replayer and command line.

def test_replayer_paces_frames_at_its_rate(receiver):
    """On a simulated clock: frame n leaves at n / rate after the start, whatever the machine's speed."""
    rep = live.VMCReplayer(WALK, to=receiver.address, rate=200.0, strip_root=True)
    now = [50.0]
    sent_at = []
    send = rep.send
    rep.send = lambda data: (sent_at.append(now[0]), send(data))

    def sleep(dt):
        assert dt > 0
        now[0] += dt

    assert rep.run(frames=40, clock=lambda: now[0], sleep=sleep) == 40
    np.testing.assert_allclose(np.diff(sent_at), 1 / 200.0, atol=1e-9)
    receiver.wait(40)
    assert len(receiver.frames) == 40
    assert [f["t"] for f in receiver.frames] == [np.float32(i / 200.0) for i in range(40)]
    f = receiver.frames[5]
    assert f["root"] == ("root", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    assert {b[0] for b in f["bones"]} >= set(live.REQUIRED_BONES)
    assert all(b[4:] == (0.0, 0.0, 0.0, 1.0) for b in f["bones"])
    rep.close()


def test_relay_refuses_non_loopback_listen(runner, capsys):
    with pytest.raises(ValueError, match="--allow-remote"):
        live.VMCRelay("192.0.2.1:39540", "127.0.0.1:39539", runner)
    from stride.cli import main

    assert main(["relay", "--listen", "192.0.2.1:39540", "--model", str(runner.path)]) == 2
    assert "loopback" in capsys.readouterr().err
    assert live.parse_address("127.0.0.1:39540") == ("127.0.0.1", 39540)
    assert live.parse_address(":5") == ("127.0.0.1", 5)
    with pytest.raises(ValueError):
        live.parse_address("localhost:notaport")


def test_cli_has_relay_and_replay():
    from stride.cli import build_parser

    p = build_parser()
    a = p.parse_args(["relay", "--delay", "8", "--forward", "127.0.0.1:1234"])
    assert a.delay == 8 and a.listen == live.DEFAULT_LISTEN and a.forward == "127.0.0.1:1234"
    b = p.parse_args(["replay", "clip.bvh", "--rate", "60", "--strip-root", "--loop"])
    assert b.rate == 60 and b.strip_root and b.loop and b.to == live.DEFAULT_LISTEN


def test_replayer_reads_any_motion_file(tmp_path):
    """`stride replay take.glb` (or .fbx): the replayer reads what `stride.io.read_motion` reads; the
    walk written as glTF sends the same canonical frames as the BVH, to float32's precision."""
    from stride.features import load_clip
    from stride.io import read_bvh
    from stride.io.gltf import write_glb

    clip = load_clip(read_bvh(WALK), fps=None)
    glb = write_glb(read_bvh(WALK), tmp_path / "walk.glb", scale_cm=clip.scale_cm, up=clip.up)
    a, b = live.VMCReplayer(WALK).canonical_frames(), live.VMCReplayer(glb).canonical_frames()
    assert a[0].shape == b[0].shape
    assert np.abs(a[0] - b[0]).max() < 0.01  # cm
