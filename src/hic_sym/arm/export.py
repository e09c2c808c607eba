"""The arm written out for the ecosystem: ``write_urdf`` (Pinocchio, RViz, ros2_control, and
``hic_sym.arm.urdf.read_urdf`` back) and ``write_mjcf`` (MuJoCo). ``ArmParams.to_urdf`` and
``ArmParams.to_mjcf`` are these, bound by ``hic_sym.arm.urdf``."""

from __future__ import annotations

from hic_sym.arm.params import ArmParams

__all__ = ["write_urdf", "write_mjcf"]


def _f(v: float) -> str:
    return repr(float(v))  # shortest repr: a round trip is exact


def write_urdf(p: ArmParams, name: str = "hic_arm") -> str:
    """The arm as URDF, in its plane's x-y: ``base_link``, ``link1`` .. ``linkn`` turned by revolute
    joints (``joint_names``, or ``joint1`` .. ``jointn``) about +z or -z (``axis_sign``), each at
    the end of the previous link (the first at ``base``) and turned by its ``q_offset``, and a
    ``hand`` link on a fixed joint at the end of the last link. Each link's inertia is izz about the
    centre of mass (ixx = iyy = izz keep the tensor physical; planar motion does not see them);
    ``effort`` and ``velocity`` are ``tau_max`` and ``dq_max`` (0, "none", where not set).
    ``read_urdf`` of the text, with the arm's gravity, gives the arm back exactly (its ``plane`` and
    ``notes`` aside). An arm with friction has each joint's viscous and Coulomb friction as
    ``<dynamics damping friction>`` (``read_urdf(..., friction=True)`` reads them back).

    Parameters
    ----------
    p
        the arm (``ArmParams``).
    name
        the ``<robot>``'s name.
    """
    fv, fc = (v or (0.0,) * p.n for v in (p.viscous_friction, p.coulomb_friction))
    names = p.names()
    out = ['<?xml version="1.0"?>', f'<robot name="{name}">', '  <link name="base_link"/>']
    for i in range(p.n):
        I = _f(p.inertias[i])
        out += [f'  <link name="link{i + 1}">',
                '    <inertial>',
                f'      <origin xyz="{_f(p.com[i])} {_f(p.com_y[i])} 0" rpy="0 0 0"/>',
                f'      <mass value="{_f(p.masses[i])}"/>',
                f'      <inertia ixx="{I}" ixy="0" ixz="0" iyy="{I}" iyz="0" izz="{I}"/>',
                '    </inertial>',
                '  </link>']
        parent = "base_link" if i == 0 else f"link{i}"
        x, y = (p.base if i == 0 else (p.lengths[i - 1], 0.0))
        effort = 0.0 if p.tau_max is None else p.tau_max[i]
        velocity = 0.0 if p.dq_max is None else p.dq_max[i]
        out += [f'  <joint name="{names[i]}" type="revolute">',
                f'    <parent link="{parent}"/>', f'    <child link="link{i + 1}"/>',
                f'    <origin xyz="{_f(x)} {_f(y)} 0" rpy="0 0 {_f(p.q_offset[i])}"/>',
                f'    <axis xyz="0 0 {p.axis_sign[i]}"/>',
                f'    <limit lower="{_f(p.q_min[i])}" upper="{_f(p.q_max[i])}" '
                f'effort="{_f(effort)}" velocity="{_f(velocity)}"/>',
                *([f'    <dynamics damping="{_f(fv[i])}" friction="{_f(fc[i])}"/>']
                  if p.has_friction else []),
                '  </joint>']
    out += ['  <link name="hand"/>', '  <joint name="hand_joint" type="fixed">',
            f'    <parent link="link{p.n}"/>',
            '    <child link="hand"/>', f'    <origin xyz="{_f(p.lengths[-1])} 0 0" rpy="0 0 0"/>',
            '  </joint>',
            '</robot>']
    return "\n".join(out) + "\n"


def write_mjcf(p: ArmParams, h: float = 1e-3) -> str:
    """The arm as MuJoCo MJCF: hinges ``j1`` .. ``jn`` about +z or -z in bodies ``l1`` .. ``ln``
    (each at the end of the previous link, the first at ``base``, turned by its ``q_offset``), each
    with its mass, centre of mass and inertia about z (the two others I + 1e-3, which planar motion
    does not see), no armature, damping or contact, a torque motor on each joint, gravity along -y,
    RK4 with step ``h`` (s), and a ``hand`` site at the end of the last link.

    Parameters
    ----------
    p
        the arm (``ArmParams``).
    h
        the simulator's time step (s), which the MJCF's ``<option timestep>`` holds.
    """
    body = ""
    for i in reversed(range(p.n)):
        x, y = p.base if i == 0 else (p.lengths[i - 1], 0.0)
        site = f'<site name="hand" pos="{p.lengths[i]} 0 0"/>' if i == p.n - 1 else ""
        Ixy = p.inertias[i] + 1e-3
        turn = f' axisangle="0 0 1 {p.q_offset[i]!r}"' if p.q_offset[i] else ""
        body = (
            f'<body name="l{i + 1}" pos="{x!r} {y!r} 0"{turn}><joint name="j{i + 1}" type="hinge" '
            f'axis="0 0 {p.axis_sign[i]}" armature="0" damping="0"/><inertial '
            f'pos="{p.com[i]!r} {p.com_y[i]!r} 0" '
            f'mass="{p.masses[i]!r}" diaginertia="{Ixy!r} {Ixy!r} '
            f'{p.inertias[i]!r}"/>{site}{body}</body>')
    motors = "".join(f'<motor joint="j{i + 1}" gear="1"/>' for i in range(p.n))
    return (
        f'<mujoco><compiler angle="radian"/><option timestep="{h}" integrator="RK4" gravity="0 '
        f'{-p.gravity} 0"><flag contact="disable"/></option><worldbody>{body}</worldbody>'
        f'<actuator>{motors}</actuator></mujoco>')
