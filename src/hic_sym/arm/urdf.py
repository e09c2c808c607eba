"""Arms in the ecosystem's formats: ``read_urdf`` (a planar serial chain from a URDF file or string,
as real arms publish it) and ``write_urdf`` / ``write_mjcf`` (the same arm for Pinocchio, MuJoCo,
RViz, ros2_control). ``ArmParams.from_urdf``, ``ArmParams.to_urdf`` and ``ArmParams.to_mjcf`` are
these, bound to ``ArmParams`` at the end of this module (``hic_sym`` imports it), so that
``params``, the lower module, never imports this one.

The XML is parsed with lxml, strictly (a syntax error is refused with the parser's message and
line), and the URDF elements with **yourdfpy** (maintained, pure Python on lxml, a strict reader of
the URDF spec). Meshes are not loaded: only the kinematic and inertial elements are read, and
nothing is printed.

What a URDF must describe, and how it becomes an ``ArmParams`` (each refusal is one ValueError
naming the file and the joint or link):

- **A serial chain of revolute joints** (``revolute`` or ``continuous``) from ``base_link``
  (default: the URDF's root) to ``tip_link``. Fixed joints before the first moving one
  (``world -> link1``) are folded into the base; links fixed to a moving link (a sensor, a camera, a
  handle) have their inertials merged into it, as Pinocchio does; a moving joint off the chain to
  the tip is held at 0 and merged likewise (said in ``notes``).
- **Parallel axes**, in any direction: the arm's plane is normal to them. The first check of a
  non-planar arm is "not a planar arm: the axis of joint X is not parallel to joint Y's"
  (``AXIS_TOLERANCE``). A joint whose axis is the opposite of the first's has ``axis_sign`` -1:
  **q stays the URDF's joint angle**, same sign, so commands go to the device unchanged.
- **The plane's coordinates** (the task space: x_d, the wall, F_e). Its y axis points up (against
  the URDF world's -z projected into the plane) when gravity has a component in the plane, and its
  x axis is the base link's x (or y) axis projected into the plane otherwise; x, y and the first
  joint's axis (or its opposite) are right-handed, the origin is the base link's origin (seen along
  the axis). ``plane`` records the embedding in the URDF root's frame: its origin there is that
  point moved along the axis to the hand's height (the plane through the hand), and its x and y
  axes.
- **Geometry at q = 0.** Each joint's in-plane offset (any direction) and the rotations about the
  axis become the links' lengths (joint to joint, the last to the hand), the constant angle offsets
  ``q_offset`` and the base offset ``base``. Offsets along the axis are out of the plane: dropped,
  and said in ``notes``.
- **The hand**: the origin of ``tip_link`` (default: the one leaf of the chain), plus ``tip_offset``
  (m, in the tip link's frame) for chains with no hand frame; or, where no hand point is needed
  (identification), ``hand=False``: a placeholder hand, said in ``notes`` (``NO_HAND``).
- **Inertials**: a link's centre of mass anywhere in the plane (``com`` along the link, ``com_y``
  off it), its mass, and the inertia about the axis through the centre of mass from the full tensor
  (rotated, merged). A moving link with no mass is refused.
- **Joint limits**: ``lower`` and ``upper``; a continuous joint, or an exporter's
  ``lower = upper = 0`` ("no limit"), needs ``joint_limits={name: (lo, hi)}`` (rad), which may also
  override a file's. ``effort`` becomes ``tau_max`` (the controller's default torque limit) and
  ``velocity`` ``dq_max``, where every joint of the chain gives a positive one.
- **Gravity**: ``gravity=None`` is the URDF world's -z at 9.81 m/s^2 projected into the plane (a
  vertical arm gets all of it, a horizontal one none), said in ``notes``; a number is used as given,
  along the plane's -y.
"""

from __future__ import annotations

import math

import numpy as np

from hic_sym.arm.export import write_mjcf, write_urdf
from hic_sym.arm.params import ArmParams, floats, short_number, small_inertia_notes
from hic_sym.arm.urdf_tree import UrdfTree, joint_axis, link_inertial, load_urdf

__all__ = ["read_urdf", "write_urdf", "write_mjcf", "TOLERANCE", "AXIS_TOLERANCE", "G_WORLD",
           "NO_HAND"]

TOLERANCE = 1e-9  # m: a length below this is zero (a joint on the previous one's axis)
# rad: how far from parallel two joint axes may be (exporters write exact unit axes)
AXIS_TOLERANCE = 1e-9
G_WORLD = 9.81  # m/s^2 along the URDF world's -z (REP 103; Gazebo's and Pinocchio's default)
NO_HAND = "no hand frame"  # how the note of a placeholder hand (read_urdf's hand=False) starts


_num = short_number  # a number in plain text: 0.1, not np.float64(0.1)


def _vec(v) -> str:
    return "(" + ", ".join(_num(x) for x in v) + ")"


def read_urdf(source, base_link: str | None = None, tip_link: str | None = None, tip_offset=None,
              joint_limits: dict | None = None, gravity: float | None = None,
              friction: bool = False, hand: bool = True) -> ArmParams:
    """An ``ArmParams`` from ``source``, a URDF file path or string (the module's docstring says
    what is read, how, and what is refused). ``base_link``: the chain's start (default: the root);
    ``tip_link``: the hand's link (default: the chain's one leaf); ``tip_offset``: the hand in the
    tip link's frame (m, 3 floats); ``joint_limits``: {joint name: (lo, hi)} (rad); ``gravity``:
    m/s^2 along the plane's -y, or None for the URDF world's; ``friction``: read the joints'
    ``<dynamics damping friction>`` as their viscous and Coulomb friction (default False: a URDF's
    are often guesses, and they would act); ``hand`` False: a chain without a hand frame gets a
    placeholder hand (``NO_HAND``), not a refusal."""
    robot, name = load_urdf(source)
    tree = UrdfTree(robot, name)
    base = tree.link("base_link", base_link) or tree.root
    tip = tree.link("tip_link", tip_link)
    offset = np.zeros(3) if tip_offset is None else np.asarray(floats("tip_offset", tip_offset, 3))
    _check_base(tree, name, base)
    chain, tip, short = tree.chain(base, tip)
    moving = [j for j in chain if j.type != "fixed"]
    # each moving joint's frame in the base's, at q = 0, and its axis there: parallel, or not an arm
    # for hic_sym (said before anything else, since nothing else would help)
    T_base = np.linalg.inv(tree.world(base))
    frames = [T_base @ tree.world(j.child) for j in moving]
    axes = [F[:3, :3] @ joint_axis(j) for F, j in zip(frames, moving)]
    no_hand = _check_chain(name, base, tip, chain, moving, axes, short, tip_offset is None, hand)
    E, normal, g_plane, g_note = _plane(axes[0], T_base, gravity)
    notes = [g_note]
    # said in the notes
    offset = _placeholder_hand(frames, moving, E, tip, notes) if no_hand else offset
    sign = [1 if float(a @ normal) > 0 else -1 for a in axes]
    # points in the plane: the joints, then the hand
    hand_point = T_base @ tree.world(tip) @ np.append(offset, 1.0)
    points3 = [F[:3, 3] for F in frames] + [hand_point[:3]]
    P = [E.T @ p for p in points3]
    height = [float(normal @ p) for p in points3]
    lengths, angles = _links(tree, name, moving, frames, E, tip, offset)
    q_offset = [angles[0]] + [_wrap(angles[i] - angles[i - 1]) for i in range(1, len(angles))]
    if max(height) - min(height) > TOLERANCE:
        notes.append(
            f"offsets along the joint axes (out of the plane) dropped: up to "
            f"{_num(max(height) - min(height))} m")
    masses, com, com_y, inertias, held = _bodies(tree, chain, moving, frames, E, normal, angles)
    notes += small_inertia_notes([j.child for j in moving], lengths, masses, com, com_y, inertias)
    q_min, q_max = _limits(name, moving, joint_limits)
    effort, velocity = _per_joint(moving, "effort"), _per_joint(moving, "velocity")
    notes += held + (["no effort limit on every joint: tau_max is the controller's default"]
                     if effort is None else [])
    origin = normal * float(normal @ hand_point[:3])  # the plane through the hand
    T_root = tree.world(base)
    plane = np.concatenate([T_root[:3, :3] @ origin + T_root[:3, 3], T_root[:3, :3] @ E[:, 0],
                            T_root[:3, :3] @ E[:, 1]])
    try:
        return ArmParams(lengths=tuple(lengths), masses=tuple(masses), com=tuple(com),
                         inertias=tuple(inertias), q_min=q_min, q_max=q_max, gravity=g_plane,
                         com_y=_snap(com_y), q_offset=_snap(q_offset), axis_sign=tuple(sign),
                         base=_snap(P[0]), tau_max=effort, dq_max=velocity,
                         joint_names=tuple(j.name for j in moving),
                         plane=tuple(float(v) for v in plane), notes=tuple(notes),
                         **(_dynamics(moving) if friction else {}))
    except ValueError as exc:  # the arm's own checks (a negative inertia, say), named for the file
        raise ValueError(f"{name}: {exc}") from None


def _check_base(tree, name: str, base: str) -> None:
    """ValueError if ``base`` is below a moving joint (the base must not move)."""
    link = base
    while link in tree.parent_joint:
        j = tree.parent_joint[link]
        if j.type != "fixed":
            raise ValueError(
                f"{name}: base_link {base!r} is below moving joint {j.name!r}; "
                "choose a link above it")
        link = j.parent


def _check_chain(name: str, base: str, tip: str, chain, moving, axes, short, no_offset: bool,
                 hand: bool) -> bool:
    """ValueError unless the chain from ``base`` to ``tip`` is an arm for hic_sym: parallel axes
    (``axes``, in the base's frame; checked first), a chain to the tip (``short``: why not, or
    None), revolute joints only, at least two of them, and a hand frame (or ``hand`` False).
    Whether the chain has no hand frame (its last joint moving, and no tip offset given)."""
    for j, a in zip(moving[1:], axes[1:]):
        if np.linalg.norm(np.cross(a, axes[0])) > AXIS_TOLERANCE:
            raise ValueError(
                f"{name}: not a planar arm: the axis of joint {j.name!r} {_vec(a)} is not parallel "
                f"to that of joint {moving[0].name!r} {_vec(axes[0])} (in "
                f"the frame of link {base!r})")
    if short is not None:
        raise ValueError(f"{name}: {short}")
    for j in moving:
        if j.type not in ("revolute", "continuous"):
            raise ValueError(
                f"{name}: joint {j.name!r} is {j.type}; hic_sym models revolute joints only")
    if len(moving) < 2:
        raise ValueError(
            f"{name}: the chain from {base!r} to {tip!r} has {len(moving)} moving joints; hic_sym "
            "needs at least 2")
    if (no_hand := chain[-1].type != "fixed" and no_offset) and hand:
        raise ValueError(
            f"{name}: the chain ends at link {tip!r}, moved by joint {chain[-1].name!r}: there is "
            f"no hand frame; give tip_offset (the hand in the frame of {tip!r}, m; CLI: "
            "--tip-offset X,Y,Z)")
    return no_hand


def _links(tree, name: str, moving, frames, E, tip: str, offset) -> tuple[list, list]:
    """(lengths, angles): each link's length in the plane (joint to joint, the last to the hand)
    and its direction there at q = 0 (rad); ValueError for a link with no length in the plane."""
    # each link's vector to the next joint (the hand, for the last) in its own frame, composed of
    # the file's origins alone, then turned into the plane: exact for links the file writes along an
    # axis
    ends = [moving[i + 1].child for i in range(len(moving) - 1)]
    rel = [tree.relative(moving[i].child, ends[i])[:3, 3] for i in range(len(ends))]
    rel.append((tree.relative(moving[-1].child, tip) @ np.append(offset, 1.0))[:3])
    lengths, angles = [], []
    for i in range(len(moving)):
        d = E.T @ (frames[i][:3, :3] @ rel[i])
        length = float(np.hypot(*d))
        if length < TOLERANCE:
            what = f"joint {moving[i + 1].name!r}" if i + 1 < len(moving) else f"the hand ({tip!r})"
            raise ValueError(
                f"{name}: link {moving[i].child!r} has no length in the plane: {what} is on the "
                f"axis of joint {moving[i].name!r}"
                + ("; give tip_offset" if i + 1 == len(moving) else ""))
        lengths.append(length)
        angles.append(math.atan2(d[1], d[0]))
    return lengths, angles


def _snap(values) -> tuple[float, ...]:
    """Rotations' rounding (1e-17 where the file says 0) set to 0, so a file's straight links stay
    straight (the model's closed forms apply): below 1e-12 (m or rad), far under any file's
    digits."""
    return tuple(0.0 if abs(float(v)) < 1e-12 else float(v) for v in values)


def _wrap(a: float) -> float:
    """An angle in (-pi, pi]."""
    w = math.remainder(a, 2 * math.pi)
    return math.pi if w == -math.pi else w


def _placeholder_hand(frames, moving, E, tip: str, notes: list) -> np.ndarray:
    """A hand for a chain without one (``hand=False``), its note appended: in the tip link's frame
    along its x axis (y, if x is the joint's axis), as far from the last joint as that is from the
    one before."""
    a = joint_axis(moving[-1])  # the last joint's axis in its child's (the tip link's) frame
    # x, else y
    u = next(v - (v @ a) * a for v in np.eye(3) if np.linalg.norm(v - (v @ a) * a) > 0.5)
    d = float(np.linalg.norm(E.T @ (frames[-1][:3, 3] - frames[-2][:3, 3])))
    notes.append(
        f"{NO_HAND}: the chain ends at link {tip!r}, moved by joint {moving[-1].name!r}; the hand "
        f"is a placeholder {_num(d)} m from that joint (identification needs no hand point; give "
        "tip_offset to place it)")
    return d * u / np.linalg.norm(u)


def _plane(axis, T_base, gravity):
    """(E, normal, gravity in the plane, the note): E's columns the plane's x and y in the base's
    frame."""
    g_world = T_base[:3, :3] @ np.array([0.0, 0.0, -G_WORLD])  # the root's -z, in the base's frame
    g_in = g_world - (g_world @ axis) * axis
    g_mag = float(np.linalg.norm(g_in))
    if g_mag > 1e-9 * G_WORLD:
        ey = -g_in / g_mag
        normal = axis
        ex = np.cross(ey, normal)
        # the base's x (or y, z) seen along ex
        ref = next(v for v in np.eye(3) if abs(v @ ex) > 1e-9)
        if ex @ ref < 0:
            normal, ex = -normal, -ex
    else:
        normal = axis if (axis @ -g_world) > 0 else -axis
        ref = next(v for v in np.eye(3) if np.linalg.norm(v - (v @ normal) * normal) > 1e-6)
        ex = ref - (ref @ normal) * normal
        ex = ex / np.linalg.norm(ex)
        ey = np.cross(normal, ex)
    tilt = math.degrees(math.acos(min(1.0, g_mag / G_WORLD)))
    if gravity is None:
        g = g_mag if g_mag > 1e-9 * G_WORLD else 0.0
        if g == 0.0:
            note = "gravity 0: the arm's plane is horizontal (the URDF world's -z is normal to it)"
        elif tilt < 1e-6:
            note = f"gravity {_num(g)} m/s^2 along the plane's -y: the arm's plane is vertical"
        else:
            note = (f"gravity {_num(g)} m/s^2 along the plane's -y: the arm's plane is "
                    f"{_num(90 - tilt)} deg from horizontal")
    else:
        g = float(gravity)
        note = (f"gravity {_num(g)} m/s^2 along the plane's -y, as given (the URDF world's would "
                f"be {_num(g_mag)})")
    return np.column_stack([ex, ey]), normal, g, note


def _bodies(tree, chain, moving, frames, E, normal, angles):
    """Each moving link's mass, com, com_y and inertia about the axis, with what is fixed to it
    merged, computed in the link's own frame (exact for a link alone whose inertial the file
    writes on an axis)."""
    masses, com, com_y, inertias, held = [], [], [], [], []
    on_chain = {j.name for j in chain}
    for i, j in enumerate(moving):
        parts = [j.child]
        # the links fixed to this one up to the next moving joint of the chain, and their subtrees
        # off it
        stack = [j.child]
        while stack:
            link = stack.pop()
            for k in tree.children.get(link, []):
                if k.name in on_chain and k.type != "fixed":
                    continue  # the next moving link
                if k.type != "fixed":
                    held.append(
                        f"joint {k.name!r} is off the chain: held at 0, its "
                        f"links merged into {j.child!r}")
                parts.append(k.child)
                stack.append(k.child)
        bodies = []
        for link in parts:
            m, c, I = link_inertial(tree.links[link])
            F = tree.relative(j.child, link)
            bodies.append((m, F[:3, :3] @ c + F[:3, 3], F[:3, :3] @ I @ F[:3, :3].T))
        m_total = sum(b[0] for b in bodies)
        if m_total <= 0.0:
            raise ValueError(
                f"{tree.name}: link {j.child!r} (moved by joint {j.name!r}) has no mass"
                + (f" (nor the links fixed to it: {', '.join(parts[1:])})"
                   if len(parts) > 1 else ""))
        if len(bodies) == 1:
            c, I_c = bodies[0][1], bodies[0][2]
        else:  # the merged body: its centre of mass, and the parallel-axis theorem
            c = sum(m * ck for m, ck, _ in bodies) / m_total
            I_c = sum(Ik + m * ((ck - c) @ (ck - c) * np.eye(3) - np.outer(ck - c, ck - c))
                      for m, ck, Ik in bodies)
        R = frames[i][:3, :3]
        r = E.T @ (R @ c)  # from the joint, in the plane
        ca_, sa = math.cos(angles[i]), math.sin(angles[i])
        n_local = R.T @ normal
        masses.append(m_total)
        com.append(float(ca_ * r[0] + sa * r[1]))
        com_y.append(float(-sa * r[0] + ca_ * r[1]))
        inertia = float(n_local @ I_c @ n_local)
        # rounding of a zero inertia is allowed, a negative one is an error in the file
        if inertia < -1e-12:
            raise ValueError(
                f"{tree.name}: link {j.child!r} has a negative inertia about joint {j.name!r}'s "
                f"axis ({_num(inertia)} kg m^2)")
        inertias.append(max(0.0, inertia))
    return masses, com, com_y, inertias, held


def _limits(name, moving, joint_limits):
    given = dict(joint_limits or {})
    names = {j.name for j in moving}
    for k in given:
        if k not in names:
            raise ValueError(
                f"{name}: joint_limits names {k!r}, not a moving joint of the chain "
                f"({', '.join(sorted(names))})")
    q_min, q_max = [], []
    for j in moving:
        if j.name in given:
            lo, hi = floats(f"joint_limits[{j.name!r}]", given[j.name], 2)
        else:
            lim = j.limit
            lo = None if lim is None or lim.lower is None else float(lim.lower)
            hi = None if lim is None or lim.upper is None else float(lim.upper)
            if j.type == "continuous" or lo is None or hi is None or lo == hi:
                why = "is continuous" if j.type == "continuous" else (
                    "has lower = upper = " + _num(lo) + " (no limit)"
                    if lo is not None and lo == hi else "has no limits")
                raise ValueError(
                    f"{name}: joint {j.name!r} {why}; the joint-limit task needs them: pass "
                    f"joint_limits={{{j.name!r}: (lo, hi)}} in rad (CLI: "
                    f"--joint-limit {j.name}=LO:HI)")
        if not lo < hi:
            raise ValueError(
                f"{name}: the limits of joint {j.name!r} must have lower < upper, got "
                f"{_num(lo)} and {_num(hi)}")
        q_min.append(lo)
        q_max.append(hi)
    return tuple(q_min), tuple(q_max)


def _per_joint(moving, attr):
    vals = [None if j.limit is None else getattr(j.limit, attr) for j in moving]
    if all(v is not None and float(v) > 0 for v in vals):
        return tuple(float(v) for v in vals)
    return None


def _dynamics(moving) -> dict:
    """The joints' ``<dynamics damping friction>`` (0 where absent) as the arm's friction fields."""
    dyn = [(0.0, 0.0) if j.dynamics is None else (float(j.dynamics.damping or 0.0),
                                                  float(j.dynamics.friction or 0.0))
           for j in moving]
    return {"viscous_friction": tuple(d[0] for d in dyn),
            "coulomb_friction": tuple(d[1] for d in dyn)}


def _from_urdf(cls, source, base_link: str | None = None, tip_link: str | None = None,
               tip_offset=None, joint_limits: dict | None = None, gravity: float | None = None,
               friction: bool = False, hand: bool = True) -> ArmParams:
    """The planar chain of a URDF, ``source`` (a file path or the XML as a string):
    ``hic_sym.arm.urdf.read_urdf``, whose docstring says what ``base_link``, ``tip_link``,
    ``tip_offset``, ``joint_limits``, ``gravity``, ``friction`` and ``hand`` do."""
    return read_urdf(source, base_link=base_link, tip_link=tip_link, tip_offset=tip_offset,
                     joint_limits=joint_limits, gravity=gravity, friction=friction, hand=hand)


# The README's spelling, bound here and not defined in params: params stays below this module.
ArmParams.from_urdf = classmethod(_from_urdf)
ArmParams.to_urdf = write_urdf
ArmParams.to_mjcf = write_mjcf
