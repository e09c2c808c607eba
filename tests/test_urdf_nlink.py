"""Your arm, not only the paper's: URDF in and out (checked against Pinocchio's own URDF parser and
MuJoCo's MJCF compiler, in test_model), and the controller for planar arms of n >= 3 joints (the law
against a numpy re-derivation on Pinocchio's model, the closed loop, the joint-limit task)."""

import importlib.util
import math

import casadi as ca
import numpy as np
import pytest
from reference_pinocchio import PinArm

import hic_sym
from conftest import ARMS, random_arm, random_states
from hic_sym import ArmParams, Reference, Scenario
from hic_sym.control.gains import ControllerGains
from hic_sym.control.tasks import null_basis_expr, null_vector_expr
from hic_sym.sim.environment import FREE_SPACE
from hic_sym.studies import analysis

# only the tests that read a URDF need yourdfpy (writing one, the null bases, do not)
needs_yourdfpy = pytest.mark.skipif(importlib.util.find_spec("yourdfpy") is None,
                                    reason="the urdf extra is not installed")

DEG = math.pi / 180
URDF_ARMS = {name: ARMS[name] for name in ("paper", "paper_gravity", "rand4", "rand4_g", "rand5",
                                           "rand5_g")}


@needs_yourdfpy
@pytest.mark.parametrize("name", sorted(URDF_ARMS))
def test_round_trip_is_exact(name):
    p = URDF_ARMS[name]
    q = ArmParams.from_urdf(p.to_urdf(), gravity=p.gravity)
    assert q == p  # repr-formatted floats: exact, so well within the 1e-12 asked


@needs_yourdfpy
@pytest.mark.parametrize("name", sorted(URDF_ARMS))
def test_model_from_urdf_agrees_with_pinocchio_reading_the_same_urdf(name):
    """At seeded random states: M, C dq, G, fk and J of our model built from the URDF, against
    Pinocchio's own URDF parser on the same text. Tolerance 1e-10: two exact formulations in double,
    rounding of O(1) quantities through a few dozen operations."""
    p = URDF_ARMS[name]
    urdf = p.to_urdf()
    model = hic_sym.ArmModel(ArmParams.from_urdf(urdf, gravity=p.gravity))
    pin = PinArm.from_urdf(urdf, p.gravity)
    qs, dqs = random_states(p, 10, seed=13)
    for q, dq in zip(qs, dqs):
        np.testing.assert_allclose(np.array(model.M(q)), pin.M(q), atol=1e-10)
        np.testing.assert_allclose(np.array(model.C(q, dq)) @ dq, pin.Cdq(q, dq), atol=1e-10)
        np.testing.assert_allclose(np.array(model.G(q)).ravel(), pin.G(q), atol=1e-10)
        np.testing.assert_allclose(np.array(model.fk(q)).ravel(), pin.fk(q), atol=1e-12)
        np.testing.assert_allclose(np.array(model.J(q)), pin.J(q), atol=1e-12)


# --- refusals
# -----------------------------------------------------------------------------------------

def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


BASE = ARMS["rand4"].to_urdf()


@needs_yourdfpy
@pytest.mark.parametrize("urdf, message", [
    (_edit(BASE, '<joint name="joint2" type="revolute">', '<joint name="joint2" type="prismatic">'),
     "joint 'joint2' is prismatic"),
    (_edit(BASE, '<joint name="joint3" type="revolute">',
           '<joint name="joint3" type="continuous">'),
     "joint 'joint3' is continuous; the joint-limit task needs them"),
    (_edit(BASE.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 1 0"/>', 2), '<axis xyz="0 1 0"/>',
           '<axis xyz="0 0 1"/>'),
     "not a planar arm: the axis of joint 'joint2' (0, 1, 0) is not parallel to that of joint "
     "'joint1' (0, 0, 1)"),
    (
    _edit(BASE, '<link name="hand"/>',
          '<link name="hand"/><link name="spur"/><joint name="spur_joint" type="revolute">'
          '<parent link="link2"/><child link="spur"/><axis xyz="0 0 '
          '1"/><limit lower="-1" upper="1"/>'
          '</joint><link name="spur2"/><joint name="spur2_joint" type="revolute"><parent '
          'link="spur"/><child link="spur2"/>'
          '<axis xyz="0 0 1"/><limit lower="-1" upper="1"/></joint>'),
           "the chain branches at link 'link2'"),
    (BASE.replace(BASE[BASE.index('<link name="link4">'):BASE.index('</link>',
        BASE.index('<link name="link4">')) + 7],
                  '<link name="link4"/>'), "link 'link4' (moved by joint 'joint4') has no mass"),
])
def test_refusals_name_the_joint_or_link(urdf, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        ArmParams.from_urdf(urdf)


@needs_yourdfpy
def test_out_of_plane_centres_of_mass_and_fixed_sensors_are_accepted():
    """A centre of mass 1 cm off the plane is dropped (planar motion does not see it; said in the
    notes), and a massless sensor fixed to link2 is merged into it (no change): the same arm."""
    com = repr(ARMS["rand4"].com[2])
    off = _edit(BASE, f'<origin xyz="{com} 0.0 0" rpy="0 0 0"/>',
                f'<origin xyz="{com} 0.0 0.01" rpy="0 0 0"/>')
    p = ArmParams.from_urdf(off, gravity=0.0)
    assert p == ARMS["rand4"]
    sensor = _edit(BASE, '<link name="hand"/>',
                   '<link name="hand"/><link name="spur"/><joint name="spur_joint" type="fixed">'
                   '<parent link="link2"/><child link="spur"/></joint>')
    assert ArmParams.from_urdf(sensor, gravity=0.0) == ARMS["rand4"]


@needs_yourdfpy
def test_a_file_that_does_not_parse_names_the_file(tmp_path):
    bad = tmp_path / "arm.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ValueError, match="arm.urdf is not well-formed XML"):
        ArmParams.from_urdf(bad)
    with pytest.raises(ValueError, match="cannot read the URDF"):
        ArmParams.from_urdf(tmp_path / "missing.urdf")


@needs_yourdfpy
def test_base_and_tip_links_choose_the_chain():
    # a fixed tool after the last joint is the hand; naming the tip picks it
    tool = _edit(BASE, "</robot>",
                 '<link name="tool"/><joint name="tool_joint" type="fixed"><parent link="hand"/>'
                 '<child link="tool"/><origin xyz="0.05 0 0"/></joint></robot>')
    p = ArmParams.from_urdf(tool, tip_link="tool")
    assert p.lengths[-1] == pytest.approx(ARMS["rand4"].lengths[-1] + 0.05, abs=1e-15)
    assert ArmParams.from_urdf(tool, tip_link="hand") == ARMS["rand4"]
    with pytest.raises(ValueError, match="no link named 'nowhere'"):
        ArmParams.from_urdf(BASE, base_link="nowhere")


# --- the controller for n >= 3
# -----------------------------------------------------------------------

def test_general_null_basis_is_the_closed_form_for_three_joints():
    p = ArmParams.paper()
    model = hic_sym.ArmModel(p)
    q = ca.SX.sym("q", 3)
    f = ca.Function("N", [q], [null_vector_expr(p, q), null_basis_expr(p, q, model.J(q),
            closed_form=False)])
    for qv in random_states(p, 20, seed=2)[0]:
        a, b = (np.array(v).ravel() for v in f(qv))
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("n", [4, 5])
def test_null_basis_spans_the_null_space(n):
    p = random_arm(n, 0.0, 30 + n)
    model = hic_sym.ArmModel(p)
    q = ca.SX.sym("q", n)
    f = ca.Function("N", [q], [null_basis_expr(p, q, model.J(q)), model.J(q)])
    for qv in random_states(p, 20, seed=n)[0]:
        N, J = (np.array(v) for v in f(qv))
        np.testing.assert_allclose(J @ N, 0, atol=1e-13)  # J N = 0 up to rounding
        assert np.linalg.matrix_rank(N, tol=1e-9) == n - 2  # full rank off the degenerate set


def _numpy_law(p, gains, q, dq, x_d, dx_d, ddx_d, F_d, F_e):
    """The law re-derived in numpy on Pinocchio's model (M, C dq + G, J, dJ dq from Pinocchio), the
    additional task's J_c and dJ_c dq by central differences of z(q) = N(q)^T grad Phi(q)."""
    pin = PinArm(p)
    n = p.n
    lo, hi = np.array(p.q_min), np.array(p.q_max)

    def N_of(qv):
        J = pin.J(qv)
        c = [J[:, i] for i in range(n)]
        cross = lambda a, b: a[0] * b[1] - a[1] * b[0]  # noqa: E731
        N = np.zeros((n, n - 2))
        for k in range(2, n):
            N[0, k - 2], N[1, k - 2], N[k, k - 2] = cross(c[1], c[k]), cross(c[k],
                    c[0]), cross(c[0], c[1])
        return N

    def z_of(qv):
        grad = 2 * (qv - 0.5 * (lo + hi)) / (hi - lo) ** 2 / n
        return N_of(qv).T @ grad

    eps = 1e-6

    def Jc_of(qv):
        return np.column_stack([(z_of(qv + eps * e) - z_of(qv - eps * e)) / (2 * eps)
                                for e in np.eye(n)])

    J_c = Jc_of(q)
    dt = 1e-5
    Jcdot_dq = (Jc_of(q + dt * dq) @ dq - Jc_of(q - dt * dq) @ dq) / (2 * dt)
    S, M_d, B_d, K_d = (np.array(getattr(gains, k)) for k in ("S", "M_d", "B_d", "K_d"))
    J, x = pin.J(q), pin.fk(q)
    dx = J @ dq
    ddx_cmd = S * ddx_d - (B_d * (dx - S * dx_d) + K_d * S * (x - x_d) - (1 - S) * F_d + F_e) / M_d
    z = z_of(q)
    dz = J_c @ dq
    ddz_cmd = -(gains.B_z * dz + gains.K_z * z) / gains.M_z
    W_e, W_c, W_v = np.array(gains.W_e), gains.jla * gains.W_c, np.array(gains.W_v)
    A = J.T @ np.diag(W_e) @ J + W_c * J_c.T @ J_c + np.diag(W_v)
    b = J.T @ (W_e * (ddx_cmd - pin.Jdot_dq(q, dq))) + J_c.T @ (W_c * (ddz_cmd - Jcdot_dq))
    ddq = np.linalg.solve(A, b)
    return pin.M(q) @ ddq + pin.Cdq(q, dq) + pin.G(q) + J.T @ F_e


@needs_yourdfpy
@pytest.mark.parametrize("n", [4, 5])
def test_law_for_n_joints_against_numpy_on_pinocchio(n):
    """tau of our controller (built from the URDF) against the numpy law on Pinocchio's model.
    Tolerance 1e-5 N m: the finite differences of J_c and dJ_c dq (steps 1e-6 and 1e-5) carry errors
    of about 1e-8 in z's derivatives, amplified by the DLS and the inertia (O(100))."""
    p = ArmParams.from_urdf(random_arm(n, 9.81, 60 + n).to_urdf(), gravity=9.81)
    gains = ControllerGains.paper(n)
    gains = ControllerGains(**{**gains.__dict__, "W_v": (0.5,) * n, "tau_max": (1e6,) * n})
    ctrl = hic_sym.controller("compiled", params=p)  # generated, compiled and loaded for this n
    rng = np.random.default_rng(n)
    qs, dqs = random_states(p, 5, seed=70 + n)
    for q, dq in zip(qs, dqs):
        x_d, dx_d, ddx_d = rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.5, 0.5, 2), rng.uniform(-1, 1,
                2)
        F_d, F_e = rng.uniform(-20, 20, 2), rng.uniform(-20, 20, 2)
        out = ctrl(q=q, dq=dq, x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d, F_e=F_e, W_v=gains.W_v,
                   tau_max=gains.tau_max)
        assert int(out["fault"]) & 1 == 0
        tau = np.array(out["tau"]).ravel()
        np.testing.assert_allclose(tau, _numpy_law(p, gains, q, dq, x_d, dx_d, ddx_d, F_d, F_e),
                                   atol=1e-5)
        assert np.array(out["z"]).size == n - 2


def _redundant_run(n, jla, q0_deg):
    """A 4- or 5-link arm from URDF (limits +-60 deg), a 6 cm circle around its start, W_v = 0.1."""
    L = {4: (0.25, 0.2, 0.15, 0.1), 5: (0.22, 0.18, 0.14, 0.1, 0.08)}[n]
    m = {4: (3, 2, 1.5, 1), 5: (3, 2.2, 1.6, 1.1, 0.8)}[n]
    rods = ArmParams.uniform_rods(L, m)
    P = ArmParams.from_urdf(ArmParams(**{**rods.as_dict(), "q_min": (-60 * DEG,) * n,
                                         "q_max": (60 * DEG,) * n}).to_urdf())
    q0 = tuple(np.array(q0_deg) * DEG)
    x0 = np.array(hic_sym.ArmModel(P).fk(q0)).ravel()
    ref = Reference(c=tuple(x0 - np.array([0.06, 0.0])), a=(0.06, 0.0), b=(0.0, 0.06))
    sc = Scenario("ic", (1.0, 1.0), FREE_SPACE, ref, jla=jla, q0=q0, dq0=(0.0,) * n)
    return P, hic_sym.simulate(sc, ctrl=P, W_v=(0.1,) * n, tau_max=(40.0,) * n)


@needs_yourdfpy
@pytest.mark.parametrize("n, jla_error, free_error, jla_excursion, free_excursion",
                         [(4, 2.89, 1.67, 4.4, 20.2), (5, 4.18, 1.69, 0.0, 15.3)])
def test_redundant_arm_tracks_and_the_joint_limit_task_helps(n, jla_error, free_error,
        jla_excursion, free_excursion):
    """Starting with the elbow at its -60 deg limit, the circle is reachable: both runs track it
    within 5 mm (1.7 mm without JLA; with it up to 4.2 mm for n = 5, where the DLS weighs the
    additional task against the path, W_c = 100 against W_e = 10); without JLA the elbow stays
    pinned and another joint leaves its range by ~15-20 deg, with JLA the arm uses its redundancy to
    stay within (n = 5) or nearly (n = 4, 4.4 deg). The figures of the README and docs/own_arm.md,
    at their printed rounding: max |x - x_d| to 0.005 mm, excursions to 0.05 deg."""
    q0 = [40, -60] + [-10] * (n - 2)
    _, with_jla = _redundant_run(n, True, q0)
    _, without = _redundant_run(n, False, q0)
    for r, error in ((with_jla, jla_error), (without, free_error)):
        assert r.diverged is None
        # the README's figures at their printed rounding (0.01 mm)
        assert analysis.max_tracking_error(r) * 1e3 == pytest.approx(error, abs=0.005)
    assert analysis.worst_excursion(with_jla) == pytest.approx(jla_excursion, abs=0.05)
    assert analysis.worst_excursion(without) == pytest.approx(free_excursion, abs=0.05)
    assert with_jla.Phi[-1] < without.Phi[-1]  # the mean squared distance from mid-range, lower
    assert with_jla.z.shape == (len(with_jla.t), n - 2)


def test_the_joint_limit_task_does_not_bound_the_worst_joint():
    """JLA drives z = N^T grad(Phi) to zero, which lowers the *mean* squared distance from mid-range
    and holds at any stationary point of Phi along the self-motion: it does not bound the worst
    joint. From q0 = (30, -30, -30, -30) deg on the 4-link arm, a joint passes its limit by 4.1 deg
    with JLA, where the run without it stays at least 10.3 deg inside every limit (docs/own_arm.md's
    figures, to 0.05 deg)."""
    q0 = [30, -30, -30, -30]
    P, with_jla = _redundant_run(4, True, q0)
    _, without = _redundant_run(4, False, q0)
    q = np.degrees(without.q)
    margin = np.minimum(np.degrees(P.q_max) - q, q - np.degrees(P.q_min)).min()
    assert analysis.worst_excursion(with_jla) == pytest.approx(4.1, abs=0.05)
    assert analysis.worst_excursion(without) == 0.0 and margin == pytest.approx(10.3, abs=0.05)


def test_an_implausibly_small_link_inertia_is_noted(tmp_path):
    """A link whose centre of mass is on its joint's axis and whose inertia is tiny (the SCARA of
    issue 36: the hand's effective mass three orders below its own) loads with a note stating the
    criterion, J = I + m |c|^2 below 1e-3 m l^2 about its joint; just above the floor, and the
    paper's and the four-link arms (J / (m l^2) = 0.58 and 1/3), none."""
    import dataclasses
    from pathlib import Path

    from hic_sym.arm.params import INERTIA_FLOOR

    paper = ArmParams.paper()
    m, l = paper.masses[2], paper.lengths[2]  # 1 kg, 0.1 m: the floor is 1e-5 kg m^2
    for J, noted in ((0.99 * INERTIA_FLOOR * m * l * l, True),
                     (1.01 * INERTIA_FLOOR * m * l * l, False)):
        arm = dataclasses.replace(paper, com=(*paper.com[:2], 0.0),
                                  inertias=(*paper.inertias[:2], J))
        path = tmp_path / "scara.urdf"
        path.write_text(arm.to_urdf())
        notes = [n for n in ArmParams.from_urdf(str(path)).notes if "implausibly small" in n]
        assert bool(notes) == noted, (J, notes)
        if noted:
            assert (notes[0].startswith("link 'link3'")
                    and "below 0.001 m l^2 = 1e-05 kg m^2" in notes[0])
    (tmp_path / "paper.urdf").write_text(paper.to_urdf())
    for urdf in (tmp_path / "paper.urdf", Path(__file__).parents[1] / "examples"
                 / "four_link.urdf"):
        assert not any("implausibly small" in n for n in ArmParams.from_urdf(str(urdf)).notes), urdf
