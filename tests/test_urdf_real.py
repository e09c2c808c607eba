"""Real arms' URDFs as they are published (tests/data, sources and licences in
tests/data/SOURCES.md): each loads given only what the file lacks (the hand point, limits for
continuous or 0/0 joints), and our model of it agrees with Pinocchio's own parser of the same file,
with the URDF world's gravity. Arms that are not planar, xacro and malformed XML are refused in one
line naming the cause."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

import hic_sym
from hic_sym import ArmParams

pin = pytest.importorskip("pinocchio")
pytestmark = pytest.mark.skipif(importlib.util.find_spec("yourdfpy") is None,
                                reason="the urdf extra is not installed")

DATA = Path(__file__).resolve().parent / "data"
# what each file lacks, and nothing more: RRBot's joints are continuous and its link3 carries two
# sensor frames (no hand); the double pendulum's limits are 0/0 and it has no hand frame; Drake's
# 3-link arm has no hand frame (its links are 0.6 m cylinders along z, so the hand is 0.6 m up
# link4). The second entry is the link whose frame (moved by tip_offset) is the hand, for Pinocchio.
REAL = {
    "rrbot": ("rrbot.urdf", "link3", dict(tip_link="link3", tip_offset=(0.0, 0.0, 0.95),
                                 joint_limits={"joint1": (-2.5, 2.5), "joint2": (-2.5, 2.5)})),
    "double_pendulum": ("double_pendulum.urdf", "link2", dict(tip_offset=(0.0, 0.0, 0.2),
                                                     joint_limits={"joint1": (-3.0, 3.0),
        "joint2": (-3.0, 3.0)})),
    "three_dof": ("three_dof_robot.urdf", "link4", dict(tip_offset=(0.0, 0.0, 0.6))),
}


def load(key):
    file, tip, kwargs = REAL[key]
    return DATA / file, ArmParams.from_urdf(DATA / file, **kwargs), kwargs, tip


class PinFile:
    """The same file as Pinocchio's URDF parser reads it: its q from ours (cos, sin for continuous
    joints), M by crba, G and C dq by rnea with Pinocchio's default gravity (the world's -z, 9.81),
    and the hand: the tip link's frame moved by tip_offset."""

    def __init__(self, path, tip_link, tip_offset):
        self.model = pin.buildModelFromUrdf(str(path))
        self.data = self.model.createData()
        self.tip = self.model.getFrameId(tip_link)
        self.offset = np.asarray(tip_offset, dtype=float)

    def q(self, q):
        out = []
        for i, joint in enumerate(self.model.joints[1:]):
            out += [math.cos(q[i]), math.sin(q[i])] if joint.nq == 2 else [q[i]]
        return np.array(out)

    def M(self, q):
        M = pin.crba(self.model, self.data, self.q(q))
        return np.triu(M) + np.triu(M, 1).T

    def rnea(self, q, dq, ddq):
        return pin.rnea(self.model, self.data, self.q(q), dq, ddq)

    def hand(self, q):
        pin.framesForwardKinematics(self.model, self.data, self.q(q))
        return self.data.oMf[self.tip].act(self.offset)


def states(p, count, seed):
    rng = np.random.default_rng(seed)
    return (rng.uniform(p.q_min, p.q_max, (count, p.n)), rng.uniform(-2.0, 2.0, (count, p.n)),
            rng.uniform(-5.0, 5.0, (count, p.n)))


@pytest.mark.parametrize("key", sorted(REAL))
def test_real_urdf_agrees_with_pinocchio_reading_the_same_file(key):
    """M, G, C dq and ID to 1e-10 (measured 1e-14 at most), the hand to 1e-12: the same rigid-body
    physics in two exact formulations in double, rounding only (the files' numbers are O(1))."""
    path, p, kwargs, tip = load(key)
    model = hic_sym.ArmModel(p)
    ref = PinFile(path, tip, kwargs["tip_offset"])
    assert [ref.model.names[i] for i in range(1, ref.model.njoints)] == list(p.names())
    o, ex, ey = np.reshape(p.plane, (3, 3))
    for q, dq, ddq in zip(*states(p, 10, seed=27)):
        zero = np.zeros(p.n)
        np.testing.assert_allclose(np.array(model.M(q)), ref.M(q), atol=1e-10)
        np.testing.assert_allclose(np.array(model.G(q)).ravel(), ref.rnea(q, zero, zero),
                                   atol=1e-10)
        np.testing.assert_allclose(np.array(model.C(q, dq)) @ dq,
                                   ref.rnea(q, dq, zero) - ref.rnea(q, zero, zero),
                                   atol=1e-10)
        np.testing.assert_allclose(np.array(model.ID(q, dq, ddq)).ravel(), ref.rnea(q, dq, ddq),
                                   atol=1e-10)
        x = np.array(model.fk(q)).ravel()
        np.testing.assert_allclose(o + x[0] * ex + x[1] * ey, ref.hand(q), atol=1e-12)


@pytest.mark.parametrize("key, gravity, joints, notes", [
    ("rrbot", 9.81, 2, "the arm's plane is vertical"),
    ("double_pendulum", 9.81, 2, "the arm's plane is vertical"),
    ("three_dof", 9.81, 3, "the arm's plane is vertical"),
])
def test_what_each_file_becomes(key, gravity, joints, notes):
    """The plane, gravity and the kept limits, read off the files by hand."""
    path, p, _, _ = load(key)
    assert p.n == joints
    # the files' vertical planes: the world's g, exact
    assert p.gravity == pytest.approx(gravity, abs=1e-12)
    assert any(notes in note for note in p.notes), p.notes
    assert notes in repr(p)  # the repr says which gravity


def test_rrbot_keeps_the_device_sign_and_merges_its_sensors():
    # RRBot turns about +y of a world whose plane is x-z: seen with the plane's y up and x along the
    # world's x, +y points into the page, so both joints count against the plane's normal; the
    # sensors (1e-5 kg each) are merged into link3; the column link1 is fixed to the world, not
    # moved
    _, p, _, _ = load("rrbot")
    assert p.axis_sign == (-1, -1)
    assert p.masses == pytest.approx((1.0, 1.0 + 2e-5), abs=1e-15)
    assert p.base == pytest.approx((0.0, 1.95), abs=1e-15)  # joint1 is 1.95 m up the column
    # 0.1 m along y dropped
    assert p.tau_max is None and any("offsets along the joint axes" in n for n in p.notes)


def test_drake_arm_keeps_effort_and_velocity():
    _, p, _, _ = load("three_dof")
    assert p.tau_max == (30.0,) * 3 and p.dq_max == (1.0,) * 3  # the file's effort and velocity
    assert p.q_min == (-1.5708,) * 3 and p.q_max == (1.5708,) * 3
    assert p.base == pytest.approx((0.0, 0.6), abs=1e-15)  # joint1 0.6 m above link1's origin


@pytest.mark.parametrize("file, kwargs, message", [
    ("ur5_robot.urdf", {},
     "not a planar arm: the axis of joint 'shoulder_lift_joint' (0, 1, 0) is not parallel to that "
     "of joint 'shoulder_pan_joint' (0, 0, 1)"),
    ("panda.urdf", {}, "not a planar arm: the axis of joint 'panda_joint2'"),
    ("panda.urdf", {"tip_link": "panda_hand"},
     "not a planar arm: the axis of joint 'panda_joint2'"),
    ("rrbot.xacro", {}, "is xacro: expand it first (`xacro "),
    ("rrbot.urdf", {"tip_link": "link3", "tip_offset": (0, 0, 0.95)},
     "joint 'joint1' is continuous; the joint-limit task needs them: pass joint_limits={'joint1': "
     "(lo, hi)}"),
    ("double_pendulum.urdf", {"tip_offset": (0, 0, 0.2)},
     "joint 'joint1' has lower = upper = 0 (no limit)"),
    ("double_pendulum.urdf", {"joint_limits": {"joint1": (-1, 1), "joint2": (-1, 1)}},
     "there is no hand frame; give tip_offset"),
    ("rrbot.urdf", {"joint_limits": {"joint1": (-1, 1), "joint2": (-1, 1)}},
     "after link 'link3' the hand could be any of hokuyo_link, camera_link; name tip_link"),
    ("double_pendulum.urdf", {"tip_offset": (0, 0, 0.2), "joint_limits": {"elbow": (-1, 1)}},
     "joint_limits names 'elbow'"),
])
def test_refusals_are_one_line_naming_file_and_cause(file, kwargs, message, capsys):
    with pytest.raises(ValueError) as info:
        ArmParams.from_urdf(DATA / file, **kwargs)
    text = str(info.value)
    assert message in text and file in text and "\n" not in text, text
    assert "np.float64" not in text and "array(" not in text
    assert capsys.readouterr().out == ""  # nothing on stdout


@pytest.mark.parametrize("text, message", [
    ("<robot name='x'><link name='a'></robot>",
     "is not well-formed XML: Opening and ending tag mismatch"),
    ("<?xml version='1.0' encoding='utf-8'?>\n<robot name='x'>\n<link name='a'>\n</robot>",
     "robot, line 4, column 9"),
    ("<sdf version='1.6'/>", "is not a URDF: its root element is <sdf>"),
])
def test_malformed_xml_gives_the_parsers_message_and_line(tmp_path, text, message, capsys):
    bad = tmp_path / "arm.urdf"
    bad.write_text(text)
    with pytest.raises(ValueError, match="arm.urdf") as info:
        ArmParams.from_urdf(bad)
    assert message in str(info.value) and "\n" not in str(info.value)
    captured = capsys.readouterr()
    # lxml's and yourdfpy's messages are not printed
    assert captured.out == "" and captured.err == ""


def test_an_encoding_declaration_reads_from_a_string_too():
    text = (DATA / "double_pendulum.urdf").read_text()
    assert text.startswith('<?xml version="1.0" encoding="utf-8"?>')
    _, p, kwargs, _ = load("double_pendulum")
    assert ArmParams.from_urdf(text, **kwargs) == p


def test_gravity_given_overrides_the_world_and_says_so():
    _, p, kwargs, _ = load("three_dof")
    flat = ArmParams.from_urdf(DATA / "three_dof_robot.urdf", **kwargs, gravity=0.0)
    assert flat.gravity == 0.0 and any("as given" in n for n in flat.notes)
    assert flat.lengths == p.lengths and flat.masses == p.masses


def general_arm(n, seed):
    """A random arm with every field a real URDF gives: angle offsets, both axis signs, centres of
    mass off the links' lines (and behind the joint), a base offset, effort and velocity limits."""
    rng = np.random.default_rng(seed)
    return ArmParams(lengths=tuple(rng.uniform(0.1, 0.8, n)),
                     masses=tuple(rng.uniform(0.5, 3.0, n)),
                     com=tuple(rng.uniform(-0.1, 0.5, n)),
                     inertias=tuple(rng.uniform(0.01, 0.1, n)),
                     q_min=(-2.0,) * n, q_max=(2.0,) * n, gravity=9.81,
                     com_y=tuple(rng.uniform(-0.2, 0.2, n)),
                     q_offset=tuple(rng.uniform(-3.0, 3.0, n)),
                     axis_sign=tuple(int(v) for v in rng.choice([-1, 1], n)),
                     base=tuple(rng.uniform(-0.5, 0.5, 2)), tau_max=tuple(rng.uniform(5, 50, n)),
                     dq_max=tuple(rng.uniform(1, 5, n)),
                     joint_names=tuple(f"j_{i}" for i in range(n)))


@pytest.mark.parametrize("n, seed", [(2, 1), (3, 2), (4, 3)])
def test_general_arm_round_trips_and_agrees_with_pinocchio_and_mujoco(n, seed):
    """write_urdf of an arm with every new field, read back: the same arm to rounding (1e-12: the
    offsets' cos and sin in the 4x4 origins), and our model of it against Pinocchio's parser of the
    text and MuJoCo's compiler of write_mjcf (1e-10: rounding in two exact formulations)."""
    import mujoco

    p = general_arm(n, seed)
    text = p.to_urdf()
    back = ArmParams.from_urdf(text, gravity=p.gravity)
    for field in ("lengths", "masses", "com", "inertias", "q_min", "q_max", "com_y", "q_offset",
                  "base", "tau_max",
                  "dq_max"):
        np.testing.assert_allclose(getattr(back, field), getattr(p, field), atol=1e-12,
                                   err_msg=field)
    assert back.axis_sign == p.axis_sign and back.joint_names == p.joint_names
    model = hic_sym.ArmModel(p)
    ref = pin.buildModelFromXML(text)
    # write_urdf's plane is x-y, gravity along its -y
    ref.gravity.linear = np.array([0.0, -p.gravity, 0.0])
    data = ref.createData()
    m = mujoco.MjModel.from_xml_string(p.to_mjcf(1e-3))
    d = mujoco.MjData(m)
    site = m.site("hand").id
    Mfull = np.zeros((n, n))
    for q, dq, ddq in zip(*states(p, 8, seed=seed)):
        np.testing.assert_allclose(np.array(model.ID(q, dq, ddq)).ravel(),
                                   pin.rnea(ref, data, q, dq, ddq), atol=1e-10)
        np.testing.assert_allclose(np.array(model.M(q)),
                                   np.triu(pin.crba(ref, data, q)) + np.triu(data.M, 1).T,
                                   atol=1e-10)
        pin.framesForwardKinematics(ref, data, q)
        np.testing.assert_allclose(np.array(model.fk(q)).ravel(),
                                   data.oMf[ref.getFrameId("hand")].translation[:2],
                                   atol=1e-12)
        d.qpos[:], d.qvel[:] = q, dq
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, Mfull)
        np.testing.assert_allclose(np.array(model.M(q)), Mfull, atol=1e-10)
        np.testing.assert_allclose(np.array(model.bias(q, dq)).ravel(), d.qfrc_bias, atol=1e-10)
        np.testing.assert_allclose(np.array(model.fk(q)).ravel(), d.site_xpos[site][:2], atol=1e-12)


@pytest.mark.parametrize("pitch, gravity", [(0.5, 9.81 * math.cos(0.5)), (-math.pi / 2, 0.0)])
def test_tilted_and_horizontal_planes_take_the_worlds_gravity(tmp_path, pitch, gravity):
    """The double pendulum on a world joint pitched about y: its axes (x) tilt out of the
    horizontal, so the world's -z lies partly in the plane (9.81 cos 0.5 there, the rest along the
    axes, which no joint feels), or, pitched by -90 deg, the axes are vertical and the plane
    horizontal (gravity 0). M, G and the hand against Pinocchio's parser with its default gravity
    (1e-10: rounding)."""
    text = (DATA / "double_pendulum.urdf").read_text()
    world = (
        f'<link name="world"/><joint name="mount" type="fixed"><parent link="world"/><child '
        f'link="base_link"/><origin xyz="0.1 0.2 0.3" rpy="0 {pitch!r} 0"/></joint>')
    path = tmp_path / "tilted.urdf"
    # the first link element, inside <robot>
    path.write_text(text.replace("<link", world + "<link", 1))
    _, _, kwargs, tip = load("double_pendulum")
    p = ArmParams.from_urdf(path, **kwargs)
    assert p.gravity == pytest.approx(gravity, abs=1e-12)
    assert any(("horizontal" if gravity == 0 else "deg from horizontal") in n
               for n in p.notes), p.notes
    model, ref = hic_sym.ArmModel(p), PinFile(path, tip, kwargs["tip_offset"])
    o, ex, ey = np.reshape(p.plane, (3, 3))
    for q, _, _ in zip(*states(p, 6, seed=31)):
        zero = np.zeros(p.n)
        np.testing.assert_allclose(np.array(model.M(q)), ref.M(q), atol=1e-10)
        np.testing.assert_allclose(np.array(model.G(q)).ravel(), ref.rnea(q, zero, zero),
                                   atol=1e-10)
        x = np.array(model.fk(q)).ravel()
        np.testing.assert_allclose(o + x[0] * ex + x[1] * ey, ref.hand(q), atol=1e-12)
