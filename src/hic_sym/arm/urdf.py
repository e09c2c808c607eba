"""Arms in the ecosystem's formats: ``read_urdf`` (a planar serial chain from a URDF file or string)
and ``write_urdf`` / ``write_mjcf`` (the same arm for Pinocchio, MuJoCo, RViz, ros2_control).
``ArmParams.from_urdf``, ``ArmParams.to_urdf`` and ``ArmParams.to_mjcf`` are these, bound to
``ArmParams`` at the end of this module (``hic_sym`` imports it), so that ``params``, the lower
module, never imports this one.

The URDF is parsed with **yourdfpy** (maintained, pure Python on lxml, a strict reader of the URDF
spec with the file name in its errors; ``urdf_parser_py``, ROS's parser, has had no release since
2020). Meshes are not loaded: only the kinematic and inertial elements are read.

What hic_sym's model is, and therefore what a URDF must describe (each refusal is a ValueError naming
the joint or link):

- a serial chain of revolute joints from ``base_link`` to ``tip_link`` (no branch between them; fixed
  joints after the last revolute one place the hand), every axis along +z of its frame, parallel
  (the arm's plane is x-y);
- each joint's origin on the previous link's x axis, with no rotation about x or y and none about z
  (link i runs along its x axis; a rotation about z would be a joint offset): the link length is
  the origin's x; offsets along z (out of the plane) are allowed and ignored; the first joint sits at
  the model's origin (an in-plane offset from ``base_link`` is refused);
- each moving link's inertial: its centre of mass on the link's x axis (off it in y, or off the plane
  in z, by more than ``TOLERANCE`` = 1e-9 m: refused), its mass, and its inertia about the centre of
  mass about z (the inertial frame's rotation applied); a link without one is refused;
- joint limits: a revolute joint's lower and upper; a continuous joint (no limits) is refused, since
  the joint-limit task needs them. Gravity is not in a URDF: ``gravity`` (m/s^2, along -y of the
  plane) is an argument.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hic_sym.arm.params import ArmParams

__all__ = ["read_urdf", "write_urdf", "write_mjcf", "TOLERANCE"]

TOLERANCE = 1e-9  # m (and rad for rotations): what is refused as off the plane or off the link's axis


def _load(source):
    try:
        import yourdfpy
    except ImportError:
        raise ImportError('reading a URDF needs yourdfpy: pip install -e ".[urdf]"') from None
    import io

    text, name = None, None
    if isinstance(source, Path) or (isinstance(source, str) and "<" not in source):
        name = str(source)
        try:
            text = Path(source).read_text()
        except OSError as exc:
            raise ValueError(f"cannot read the URDF {name!r}: {exc.strerror}") from None
    else:
        text, name = str(source), "the URDF string"
    try:
        return yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=False, load_meshes=False,
                                  build_collision_scene_graph=False, load_collision_meshes=False), name
    except Exception as exc:  # noqa: BLE001 - lxml and yourdfpy raise several types; all mean "did not parse"
        raise ValueError(f"{name} does not parse as URDF: {str(exc).splitlines()[0]}") from None


def read_urdf(source, base_link: str | None = None, tip_link: str | None = None, tip_offset=None,
              joint_limits: dict | None = None, gravity: float | None = None) -> ArmParams:
    """An ``ArmParams`` from a URDF file path or string (see the module's docstring for what is read
    and what is refused). ``base_link``: the chain's start (default: the URDF's root); ``tip_link``:
    the hand (default: the one leaf below base_link)."""
    robot, name = _load(source)
    joints = {j.name: j for j in robot.robot.joints}
    links = {link.name: link for link in robot.robot.links}
    children: dict[str, list] = {}
    parent_joint = {}
    for j in joints.values():
        children.setdefault(j.parent, []).append(j)
        parent_joint[j.child] = j
    root = next((n for n in links if n not in parent_joint), None)
    base = root if base_link is None else base_link
    if base not in links:
        raise ValueError(f"{name}: no link named {base!r} (links: {', '.join(links)})")
    # walk from the base to the tip
    chain, link = [], base
    while True:
        below = children.get(link, [])
        if tip_link is not None and link == tip_link:
            break
        if not below:
            if tip_link is not None:
                raise ValueError(f"{name}: link {tip_link!r} is not below {base!r}")
            break
        if len(below) > 1:
            if tip_link is None:
                raise ValueError(f"{name}: the chain branches at link {link!r} (joints "
                                 f"{', '.join(j.name for j in below)}); name tip_link to choose a branch")
            # follow the branch that leads to the tip
            path = [j for j in below if _leads_to(j.child, tip_link, children)]
            if not path:
                raise ValueError(f"{name}: link {tip_link!r} is not below {base!r}")
            below = path
        j = below[0]
        chain.append(j)
        link = j.child
    revolute = [j for j in chain if j.type != "fixed"]
    if len(revolute) < 2:
        raise ValueError(f"{name}: the chain from {base!r} has {len(revolute)} moving joints; hic_sym needs at least 2")
    last = chain.index(revolute[-1])
    for j in chain[:last]:
        if j.type == "fixed":
            raise ValueError(f"{name}: joint {j.name!r} is fixed between moving joints; merge its links")
    lengths, masses, com, inertias, q_min, q_max = [], [], [], [], [], []
    for k, j in enumerate(revolute):
        if j.type == "prismatic":
            raise ValueError(f"{name}: joint {j.name!r} is prismatic; hic_sym models revolute joints only")
        if j.type == "continuous":
            raise ValueError(f"{name}: joint {j.name!r} is continuous (no limits); the joint-limit task needs "
                             "lower and upper limits: make it revolute with a <limit>")
        if j.type != "revolute":
            raise ValueError(f"{name}: joint {j.name!r} is {j.type}; hic_sym models planar revolute joints only")
        axis = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), dtype=float)
        axis = axis / np.linalg.norm(axis)
        if np.linalg.norm(axis - (0.0, 0.0, 1.0)) > TOLERANCE:
            raise ValueError(f"{name}: joint {j.name!r} has axis {tuple(axis)}; the axes must be parallel, along "
                             "+z (the arm's plane is x-y)")
        T = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=float)
        if np.linalg.norm(T[:3, :3] - np.eye(3)) > TOLERANCE:
            raise ValueError(f"{name}: joint {j.name!r}'s origin is rotated; hic_sym's links run along x with no "
                             "offset angle (fold it into the previous joint's zero)")
        x, y = T[0, 3], T[1, 3]
        if k == 0:
            if math.hypot(x, y) > TOLERANCE:
                raise ValueError(f"{name}: joint {j.name!r} is at ({x:g}, {y:g}) in {base!r}'s plane; hic_sym puts the "
                                 "first joint at the origin (pass base_link = the link it turns)")
        else:
            if abs(y) > TOLERANCE or x <= 0:
                raise ValueError(f"{name}: joint {j.name!r} is at ({x:g}, {y:g}) in link {j.parent!r}; it must be "
                                 "on that link's +x axis")
            lengths.append(float(x))
        if j.limit is None or j.limit.lower is None or j.limit.upper is None:
            raise ValueError(f"{name}: joint {j.name!r} has no lower and upper limits")
        q_min.append(float(j.limit.lower))
        q_max.append(float(j.limit.upper))
        link = links[j.child]
        inertial = link.inertial
        if inertial is None or inertial.mass is None:
            raise ValueError(f"{name}: link {link.name!r} (moved by joint {j.name!r}) has no inertial")
        Ti = np.eye(4) if inertial.origin is None else np.asarray(inertial.origin, dtype=float)
        cx, cy, cz = Ti[:3, 3]
        if abs(cy) > TOLERANCE or abs(cz) > TOLERANCE:
            raise ValueError(f"{name}: link {link.name!r}'s centre of mass is off its x axis by ({cy:g}, {cz:g}) m "
                             f"(more than {TOLERANCE:g} m)")
        I_com = Ti[:3, :3] @ np.asarray(inertial.inertia, dtype=float) @ Ti[:3, :3].T
        masses.append(float(inertial.mass))
        com.append(float(cx))
        inertias.append(float(I_com[2, 2]))
    # the hand: the tip's origin in the last moving link, through the fixed joints after it
    T = np.eye(4)
    for j in chain[last + 1:]:
        T = T @ (np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=float))
    hx, hy = T[0, 3], T[1, 3]
    if abs(hy) > TOLERANCE or hx <= 0:
        raise ValueError(f"{name}: the hand ({chain[-1].child!r}) is at "
                         f"({hx:g}, {hy:g}) in the last moving link; it must be on that link's +x axis")
    lengths.append(float(hx))
    return ArmParams(lengths=tuple(lengths), masses=tuple(masses), com=tuple(com), inertias=tuple(inertias),
                     q_min=tuple(q_min), q_max=tuple(q_max), gravity=0.0 if gravity is None else gravity)


def _leads_to(link: str, tip: str, children: dict) -> bool:
    if link == tip:
        return True
    return any(_leads_to(j.child, tip, children) for j in children.get(link, []))


def _f(v: float) -> str:
    return repr(float(v))  # shortest repr: a round trip is exact


def write_urdf(p: ArmParams, name: str = "hic_arm") -> str:
    """The arm as URDF: ``base_link``, ``link1`` .. ``linkn`` turned by revolute ``joint1`` ..
    ``jointn`` about z, and a ``hand`` link on a fixed joint at the end of the last link. Each link's
    inertia is izz about the centre of mass (ixx = iyy = izz keep the tensor physical; planar motion
    does not see them); effort and velocity limits are placeholders (1e3 N m, 1e2 rad/s)."""
    out = ['<?xml version="1.0"?>', f'<robot name="{name}">', '  <link name="base_link"/>']
    for i in range(p.n):
        I = _f(p.inertias[i])
        out += [f'  <link name="link{i + 1}">',
                '    <inertial>',
                f'      <origin xyz="{_f(p.com[i])} 0 0" rpy="0 0 0"/>',
                f'      <mass value="{_f(p.masses[i])}"/>',
                f'      <inertia ixx="{I}" ixy="0" ixz="0" iyy="{I}" iyz="0" izz="{I}"/>',
                '    </inertial>',
                '  </link>']
        parent = "base_link" if i == 0 else f"link{i}"
        x = "0" if i == 0 else _f(p.lengths[i - 1])
        out += [f'  <joint name="joint{i + 1}" type="revolute">',
                f'    <parent link="{parent}"/>', f'    <child link="link{i + 1}"/>',
                f'    <origin xyz="{x} 0 0" rpy="0 0 0"/>', '    <axis xyz="0 0 1"/>',
                f'    <limit lower="{_f(p.q_min[i])}" upper="{_f(p.q_max[i])}" effort="1000" velocity="100"/>',
                '  </joint>']
    out += ['  <link name="hand"/>', '  <joint name="hand_joint" type="fixed">', f'    <parent link="link{p.n}"/>',
            '    <child link="hand"/>', f'    <origin xyz="{_f(p.lengths[-1])} 0 0" rpy="0 0 0"/>', '  </joint>',
            '</robot>']
    return "\n".join(out) + "\n"


def write_mjcf(p: ArmParams, h: float = 1e-3) -> str:
    """The arm as MuJoCo MJCF: hinges ``j1`` .. ``jn`` about z in bodies ``l1`` .. ``ln``, each with its
    mass, centre of mass and inertia about z (the two others I + 1e-3, which planar motion does not
    see), no armature, damping or contact, a torque motor on each joint, gravity along -y, RK4 with
    step ``h`` (s), and a ``hand`` site at the end of the last link."""
    body = ""
    for i in reversed(range(p.n)):
        pos = "0 0 0" if i == 0 else f"{p.lengths[i - 1]} 0 0"
        site = f'<site name="hand" pos="{p.lengths[i]} 0 0"/>' if i == p.n - 1 else ""
        Ixy = p.inertias[i] + 1e-3
        body = (f'<body name="l{i + 1}" pos="{pos}"><joint name="j{i + 1}" type="hinge" axis="0 0 1" '
                f'armature="0" damping="0"/><inertial pos="{p.com[i]} 0 0" mass="{p.masses[i]}" '
                f'diaginertia="{Ixy} {Ixy} {p.inertias[i]}"/>{site}{body}</body>')
    motors = "".join(f'<motor joint="j{i + 1}" gear="1"/>' for i in range(p.n))
    return (f'<mujoco><option timestep="{h}" integrator="RK4" gravity="0 {-p.gravity} 0">'
            f'<flag contact="disable"/></option><worldbody>{body}</worldbody>'
            f'<actuator>{motors}</actuator></mujoco>')


def _from_urdf(cls, source, base_link: str | None = None, tip_link: str | None = None, tip_offset=None,
               joint_limits: dict | None = None, gravity: float | None = None) -> ArmParams:
    """The planar chain of a URDF (a file path or the XML as a string): ``hic_sym.arm.urdf.read_urdf``."""
    return read_urdf(source, base_link=base_link, tip_link=tip_link, tip_offset=tip_offset, joint_limits=joint_limits,
                     gravity=gravity)


# The README's spelling, bound here and not defined in params: params stays below this module.
ArmParams.from_urdf = classmethod(_from_urdf)
ArmParams.to_urdf = write_urdf
ArmParams.to_mjcf = write_mjcf
