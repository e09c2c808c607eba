"""ROS 2 bags in and out (``hic_sym.studies.logs``): a hidden arm's log written as a bag with
``rosbags`` directly (not the package's writer) identifies as the same log in CSV does; a simulated
run written as a bag reads back equal (and opens with the ``mcap`` library); bad bags are one line
naming the topic, the joint or the stamp. Run as a script, it writes tests/data/hidden_arm.mcap."""

import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from test_identify import NOISE, Q_STEP, cad_arm, rough, trajectory

from hic_sym import ArmParams, simulate
from hic_sym.arm.regressor import friction_parameters
from hic_sym.cli import main
from hic_sym.studies.bags import write_bag
from hic_sym.studies.fourier import synthetic_log
from hic_sym.studies.identify import identify
from hic_sym.studies.logs import Log, read_bag, read_log

STORE = get_typestore(Stores.ROS2_HUMBLE)
T = STORE.types
DATA = Path(__file__).resolve().parent / "data"
JS, WR = "sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped"


def bag_with_rosbags(path, log: Log, names, storage=StoragePlugin.MCAP, topic="/joint_states",
                     order=None,
                     extra=("gripper_joint",), stamps=None, effort=True, wrench=None, zstd=False):
    """``log`` as a ROS 2 bag directory, written with rosbags alone: a JointState a sample, its
    joints listed in ``order`` (indices into ``names``, default reversed) with ``extra`` joints
    (zeros) among them, recorded at the log's t, their headers stamped ``stamps`` (ns; default the
    same); ``wrench``: a topic for the log's F_e; ``zstd``: the storage's chunks compressed."""
    order = list(range(len(names)))[::-1] if order is None else order
    listed = [names[i] for i in order] + list(extra)
    received = np.round(log.t * 1e9).astype(np.int64)  # the records' times, in order
    stamps = received if stamps is None else stamps
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    V3 = T["geometry_msgs/msg/Vector3"]
    w = Writer(path, version=9, storage_plugin=storage)
    if zstd:
        w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with w:
        c = w.add_connection(topic, JS, typestore=STORE)
        cw = w.add_connection(wrench, WR, typestore=STORE) if wrench else None
        for k, ns in enumerate(stamps):
            head = Header(stamp=Time(sec=int(ns) // 10**9, nanosec=int(ns) % 10**9), frame_id="")
            pad = np.zeros(len(extra))
            msg = T[JS](header=head, name=listed, position=np.concatenate([log.q[k, order], pad]),
                        velocity=np.zeros(0),
                        effort=np.concatenate([log.tau[k, order], pad]) if effort else np.zeros(0))
            w.write(c, int(received[k]), STORE.serialize_cdr(msg, JS))
            if cw:
                f = T["geometry_msgs/msg/Wrench"](force=V3(x=log.F_e[k, 0], y=log.F_e[k, 1], z=0.0),
                                                  torque=V3(x=0.0, y=0.0, z=0.0))
                w.write(cw, int(received[k]), STORE.serialize_cdr(T[WR](header=head, wrench=f), WR))
    return Path(path)


def test_a_hidden_arms_bag_identifies_as_its_csv(tmp_path, capsys):
    """The bar: the log of a hidden arm (the paper's with friction, the URDF a CAD 25-35 % off) as a
    bag of mcap storage, joints in another order than the URDF's and an extra one, identifies as its
    CSV: the same parameters, and within 3 % RMS of the true torques on every joint."""
    truth = ArmParams.paper()
    cad = cad_arm(truth)
    (tmp_path / "cad.urdf").write_text(cad.to_urdf())
    traj = trajectory(truth)
    a = synthetic_log(rough(truth), traj, 30.0, 1000.0, q_step=Q_STEP, tau_noise=NOISE, seed=1)
    b = synthetic_log(rough(truth), traj, 10.0, 1000.0, q_step=Q_STEP, tau_noise=NOISE, seed=2)
    a.to_csv(tmp_path / "a.csv")
    b.to_csv(tmp_path / "b.csv")
    bag_a = bag_with_rosbags(tmp_path / "a_bag", a, cad.names())  # a bag directory (metadata.yaml)
    # its one storage file
    bag_b = bag_with_rosbags(tmp_path / "b_bag", b, cad.names()) / "b_bag.mcap"
    back = read_log(bag_a, 3, cad.names())
    np.testing.assert_array_equal(back.q, a.q)  # CDR float64: the doubles themselves
    np.testing.assert_array_equal(back.tau, a.tau)
    np.testing.assert_allclose(back.t, a.t, rtol=0, atol=1e-12)  # stamps in whole nanoseconds
    from_csv = identify(cad, read_log(tmp_path / "a.csv", 3))
    from_bag = identify(cad, back)
    # the same samples, times within 1 ns of each other: the fitted rate (so the filter) differs by
    # ~1e-16 relative, which the least squares (condition ~30) leaves far below 1e-9
    np.testing.assert_allclose(from_bag.beta, from_csv.beta, rtol=1e-9, atol=0)
    np.testing.assert_allclose(from_bag.validate(read_log(bag_b, 3, cad.names())),
                               from_csv.validate(b), rtol=1e-9)
    # b without the sensor's noise
    clean = synthetic_log(rough(truth), traj, 10.0, 1000.0, q_step=Q_STEP, seed=2)
    rel = from_bag.validate(clean) / np.sqrt(np.mean(clean.tau**2, axis=0))
    # the bar's 3 %: the identified model's torques against the TRUE (noise-free) torques of the
    # validation trajectory, relative to their RMS (measured 0.8 % on each joint); identify's
    # printed validation RMS is against the noisy log and sits at the sensor's noise (0.05 N m),
    # 9-58 % of these small torques, equal for the bag and the CSV (below)
    assert (rel < 0.03).all(), rel
    printed = []
    for log, val, out in ((bag_a, bag_b, "from_bag"), (tmp_path / "a.csv", tmp_path / "b.csv",
                                                       "from_csv")):
        argv = ["identify", str(log), "--urdf", str(tmp_path / "cad.urdf"), "--validate", str(val),
                "--out", str(tmp_path / out), "--quiet"]
        assert main(argv) == 0
        # the validation RMS, 3 figures
        printed.append(capsys.readouterr().out.split("; ")[1].split(" -> ")[0])
    assert printed[0] == printed[1]
    arms = [ArmParams.from_urdf(tmp_path / o / "identified.urdf", gravity=0.0, friction=True)
            for o in ("from_bag", "from_csv")]
    # IPOPT (tol 1e-10) from one start on base parameters equal to 1e-9: the same arm to far below
    # 1e-6
    for field in ("masses", "com", "inertias", "viscous_friction", "coulomb_friction"):
        np.testing.assert_allclose(getattr(arms[0], field), getattr(arms[1], field), rtol=1e-6,
                                   atol=1e-9)


def test_a_simulated_run_round_trips_through_a_bag(tmp_path):
    assert main(["simulate", "--T", "0.5", "--out", str(tmp_path / "run.mcap"), "--quiet"]) == 0
    r = simulate("hic", T=0.5)  # the command's run: the same scenario, backend and step
    back = read_bag(tmp_path / "run.mcap", r.params.names())
    for name, want in (("q", r.q), ("dq", r.dq), ("tau", r.tau), ("F_e", r.F_e)):
        np.testing.assert_array_equal(getattr(back, name), want, err_msg=name)  # CDR float64: exact
    np.testing.assert_allclose(back.t, r.t, rtol=0, atol=1e-12)  # stamps in whole nanoseconds
    assert np.abs(r.F_e).max() > 1.0  # the check can fail: the run presses on its wall
    # an independent reader (the mcap library, Foxglove's): the topics, their types and encodings,
    # the counts
    with open(tmp_path / "run.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    got = {c.topic: (summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding,
                     c.message_encoding,
                     summary.statistics.channel_message_counts[c.id])
                     for c in summary.channels.values()}
    pt = "geometry_msgs/msg/PointStamped"
    assert got == {"/joint_states": (JS, "ros2msg", "cdr", r.t.size),
                   "/wrench": (WR, "ros2msg", "cdr", r.t.size),
                   "/reference": (pt, "ros2msg", "cdr", r.t.size),
                   "/hand": (pt, "ros2msg", "cdr", r.t.size),
                   "/fault": ("std_msgs/msg/UInt32", "ros2msg", "cdr", r.t.size)}
    _assert_series(tmp_path / "run.mcap", r)
    with pytest.raises(ValueError, match=r"^a bag is written as an \.mcap file, got '.*run\.bag'$"):
        write_bag(tmp_path / "run.bag", Log.of_run(r), r.params.names())


def _assert_series(path, r) -> None:
    """The reference, the hand and the fault bits of a run's bag, read back with rosbags' own reader
    and typestore (not the package's): equal to the run's, sample by sample, with its time."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    got = {"/reference": [], "/hand": [], "/fault": [], "t": []}
    with AnyReader([Path(path)], default_typestore=store) as reader:
        for conn, t_ns, raw in reader.messages([c for c in reader.connections if c.topic in got]):
            msg = reader.deserialize(raw, conn.msgtype)
            got[conn.topic].append(msg.data if conn.topic == "/fault"
                                   else (msg.point.x, msg.point.y))
            if conn.topic == "/fault":
                got["t"].append(t_ns * 1e-9)
    np.testing.assert_array_equal(np.array(got["/reference"]), r.x_d)  # float64 in CDR: exact
    np.testing.assert_array_equal(np.array(got["/hand"]), r.x)
    np.testing.assert_array_equal(np.array(got["/fault"]), np.asarray(r.fault).astype(int))
    # whole ns
    np.testing.assert_allclose(np.array(got["t"]) - got["t"][0], r.t - r.t[0], rtol=0, atol=1e-9)


def test_pil_writes_the_targets_run_as_a_bag(tmp_path, capsys):
    """pil --out run.mcap: the target's run (the tick on the emulated Cortex-M4F) as a bag, with the
    injected faults' bits on /fault."""
    import shutil

    from hic_sym.target import Faults, pil, run_ticks

    if shutil.which("qemu-system-arm") is None or shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("no ARM toolchain or QEMU")
    assert main(["pil", "--T", "0.3", "--out", str(tmp_path / "pil.mcap"), "--quiet"]) == 0
    assert f"wrote {tmp_path / 'pil.mcap'}" in capsys.readouterr().out
    # the command's: the default faults in the run
    faults = Faults.placed(run_ticks("hic", True, T=0.3))
    # the same run: the tick is deterministic on the target
    r = pil("hic", True, faults=faults, T=0.3).target
    # the check can fail: the injected faults latch
    assert (np.asarray(r.fault).astype(int) & 1).any()
    back = read_bag(tmp_path / "pil.mcap", r.params.names())
    np.testing.assert_array_equal(back.tau, r.tau)
    _assert_series(tmp_path / "pil.mcap", r)


def test_simulates_csv_is_a_log_identify_reads(tmp_path, capsys):
    """simulate's CSV (q, dq, the hand's force Fx, Fy, tau among other columns) is a log: identify
    reads it and, with the force's torques J^T F_e taken out, finds the simulated arm."""
    assert main(["simulate", "--out", str(tmp_path / "r.csv"), "--quiet"]) == 0
    assert main(["identify", str(tmp_path / "r.csv"), "--out", str(tmp_path / "ident"),
                 "--quiet"]) == 0
    assert "identified 13 base parameters from" in capsys.readouterr().out
    log = read_log(tmp_path / "r.csv", 3)
    assert log.F_e is not None and log.dq is not None
    p = ArmParams.paper()  # the simulated plant: the paper's arm, no friction
    ident = identify(p, log)
    truth = ident.base.of(friction_parameters(p))
    # the log is 10 significant digits of an RK4 run whose torque is held over each step, and the
    # filter's band: measured 1.0e-3 of the largest parameter; a few times that
    np.testing.assert_allclose(ident.beta, truth, atol=3e-3 * np.abs(truth).max(), rtol=0)
    # the check can fail: the wall's torques left in
    blind = identify(p, Log(log.t, log.q, log.tau))
    assert np.abs(blind.beta - truth).max() > 100 * np.abs(ident.beta - truth).max()


def _bad(tmp_path, capsys, bag, *flags) -> str:
    assert main(["identify", str(bag), "--out", str(tmp_path / "none"), "--quiet", *flags]) == 2
    err = capsys.readouterr().err
    # one line, nothing written
    assert err.count("\n") == 1 and not (tmp_path / "none").exists(), err
    return err.removeprefix(f"hic-sym: error: {bag}: ").strip()


def test_bad_bags_are_one_line_naming_the_topic_joint_or_stamp(tmp_path, capsys):
    p = ArmParams.paper()
    log = synthetic_log(rough(p), trajectory(p), 2.0, 100.0)
    names = p.names()
    good = bag_with_rosbags(tmp_path / "good", log, names)
    assert _bad(tmp_path, capsys, good, "--joint-states", "/nope") == (
        f"bag: no topic '/nope' (--joint-states); its topics: /joint_states ({JS})")
    only_wrench = tmp_path / "only_wrench"
    with Writer(only_wrench, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        w.add_connection("/ft", WR, typestore=STORE)
    assert _bad(tmp_path, capsys, only_wrench) == f"bag: no {JS} topic; its topics: /ft ({WR})"
    missing = bag_with_rosbags(tmp_path / "missing", Log(log.t, log.q[:, [0, 2]],
                                                         log.tau[:, [0, 2]]), ["joint1", "joint3"])
    assert _bad(tmp_path, capsys,
                missing) == (
        "bag: topic /joint_states: joint 'joint2' of the arm is not in the message "
        "at 0.000000000 s (its joints: joint3, joint1, gripper_joint)")
    no_effort = bag_with_rosbags(tmp_path / "no_effort", log, names, effort=False)
    assert _bad(tmp_path, capsys,
                no_effort) == ("bag: topic /joint_states: effort is empty at 0.000000000 s "
                               "(identification needs every joint's position and effort)")
    stamps = np.round(log.t * 1e9).astype(np.int64)
    stamps[[5, 6]] = stamps[[6, 5]]  # two messages' header stamps swapped (received in order)
    swapped = bag_with_rosbags(tmp_path / "swapped", log, names, stamps=stamps)
    assert _bad(tmp_path, capsys,
                swapped) == ("bag: topic /joint_states: the header stamps do not increase: "
                             "0.050000000 s (message 7) after 0.060000000 s")
    assert _bad(tmp_path, capsys, tmp_path / "absent.mcap").startswith("bag: cannot read it: ")
    # a second JointState topic: which one is asked for
    two = tmp_path / "two"
    with Writer(two, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        w.add_connection("/a", JS, typestore=STORE)
        w.add_connection("/b", JS, typestore=STORE)
    assert _bad(tmp_path, capsys,
                two).startswith(
        f"bag: 2 {JS} topics: choose one with --joint-states; its topics: /a")


def test_sqlite_bags_a_wrench_and_its_own_stamps(tmp_path):
    """A db3 (sqlite3) bag reads as an mcap one; a wrench topic is the log's F_e, interpolated onto
    the joint states' stamps where its own differ, refused where it does not cover them."""
    p = ArmParams.paper()
    log = synthetic_log(rough(p), trajectory(p), 2.0, 100.0)
    # N: smooth, so linear interpolation is close
    F = np.column_stack([np.sin(log.t), np.cos(log.t)])
    log = Log(log.t, log.q, log.tau, F_e=F)
    db = bag_with_rosbags(tmp_path / "db", log, p.names(), storage=StoragePlugin.SQLITE3,
                          wrench="/ft")
    back = read_bag(db, p.names())
    np.testing.assert_array_equal(back.q, log.q)
    np.testing.assert_array_equal(back.F_e, F)  # the same stamps: taken as they are
    assert read_bag(db, p.names(), wrench="none").F_e is None
    # the wrench at 50 Hz (every other stamp, and the last): interpolated at the 100 Hz stamps
    every = np.r_[0:log.t.size:2, log.t.size - 1]
    # no wrench topic
    assert read_bag(bag_with_rosbags(tmp_path / "none", log, p.names()), p.names()).F_e is None
    got = read_bag(_with_wrench(tmp_path / "cover", log, log.t[every], F[every], p.names()),
                   p.names()).F_e
    # sin, cos between samples 0.02 s apart: linear interpolation within (0.02)^2 / 8 of the curve
    np.testing.assert_allclose(got, F, atol=0.02**2 / 8, rtol=0)
    # the check can fail: interpolated, not the samples themselves
    assert np.abs(got - F).max() > 1e-6
    with pytest.raises(ValueError,
                       match=r"^bag: topic /ft: its stamps \(0\.000000000 s to 0\.990000000 s\) do "
                             r"not cover the joint states' \(0\.000000000 s to 1\.990000000 s\)$"):
        read_bag(_with_wrench(tmp_path / "short", log, log.t[:100], F[:100], p.names()), p.names())


def _with_wrench(path, log, wt, wF, names):
    """A bag of ``log``'s joint states and the force ``wF`` on /ft at the times ``wt`` (s)."""
    Time, Header, V3 = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"], T[
        "geometry_msgs/msg/Vector3"]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/joint_states", JS, typestore=STORE)
        cw = w.add_connection("/ft", WR, typestore=STORE)
        for times, conn in ((log.t, c), (wt, cw)):
            for k, t in enumerate(times):
                ns = int(round(t * 1e9))
                head = Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="")
                if conn is c:
                    msg = T[JS](header=head, name=list(names), position=log.q[k].copy(),
                                velocity=np.zeros(0),
                                effort=log.tau[k].copy())
                else:
                    f = T["geometry_msgs/msg/Wrench"](force=V3(x=wF[k, 0], y=wF[k, 1], z=0.0),
                                                      torque=V3(x=0.0, y=0.0, z=0.0))
                    msg = T[WR](header=head, wrench=f)
                w.write(conn, ns, STORE.serialize_cdr(msg, conn.msgtype))
    return path


# --- the committed example bag (docs/cli.md's identify command)
# --------------------------------------

def hidden_arm_log() -> Log:
    """tests/data/hidden_arm.mcap's log: the paper's arm with its masses and inertias 25-35 % off
    (``cad_arm``) and the joints' friction (``rough``), on ``trajectory``'s Fourier trajectory, 20 s
    at 100 Hz, the torques with 0.05 N m of seeded noise and q from a 16-bit encoder."""
    p = ArmParams.paper()
    return synthetic_log(rough(cad_arm(p)), trajectory(p), 20.0, 100.0, q_step=Q_STEP,
                         tau_noise=NOISE, seed=7)


def test_the_committed_bag_is_its_recipe():
    """tests/data/hidden_arm.mcap is what tests/data/SOURCES.md says (``hidden_arm_log``), and the
    paper's arm as the CAD identifies it: the masses and inertias the hidden arm has."""
    log = hidden_arm_log()
    back = read_bag(DATA / "hidden_arm.mcap", ArmParams.paper().names())
    np.testing.assert_array_equal(back.q, log.q)
    np.testing.assert_array_equal(back.tau, log.tau)
    ident = identify(ArmParams.paper(), back)
    truth = ident.base.of(friction_parameters(rough(cad_arm(ArmParams.paper()))))
    # 20 s of noisy torques: each estimate within 3 standard deviations of the truth (the z-scores
    # of test_identify.py's noisy test)
    assert np.abs((ident.beta - truth) / ident.std).max() < 3.0


if __name__ == "__main__":  # write tests/data/hidden_arm.mcap (its SOURCES.md entry)
    out = DATA / "hidden_arm.mcap"
    out.unlink(missing_ok=True)
    tmp = DATA / "hidden_arm_bag"
    bag_with_rosbags(tmp, hidden_arm_log(), ArmParams.paper().names(), order=[0, 1, 2], extra=(),
                     zstd=True)
    (tmp / "hidden_arm_bag.mcap").rename(out)
    for f in tmp.iterdir():
        f.unlink()
    tmp.rmdir()
    print(f"wrote {out} ({out.stat().st_size} bytes)", file=sys.stderr)


def test_a_recorders_jittered_stamps_are_taken_onto_their_grid_and_a_gap_is_refused(tmp_path,
        capsys):
    """A lab's bag: header stamps jitter by up to 0.3 ms on a 5-ms step (60 % of a step's 1 % that
    Log takes as is, 30 times over): read onto the grid the stamps fit, it identifies the arm as the
    unjittered log does; 20 messages dropped are a gap, one line naming the topic and the stamp."""
    truth = ArmParams.paper()
    cad = cad_arm(truth)
    log = synthetic_log(rough(truth), trajectory(truth), 20.0, 200.0, q_step=Q_STEP,
                        tau_noise=NOISE, seed=3)
    rng = np.random.default_rng(36)
    ns = np.round(log.t * 1e9).astype(np.int64)
    jittered = ns + rng.integers(-300_000, 300_001, ns.size)  # +-0.3 ms
    jittered[0], jittered[-1] = ns[0], ns[-1]
    bag = bag_with_rosbags(tmp_path / "jitter", log, cad.names(), stamps=jittered)
    back = read_bag(bag, cad.names())
    np.testing.assert_allclose(back.t, log.t, rtol=0, atol=1e-9)  # the fitted grid is the log's
    ref, got = identify(cad, log), identify(cad, back)
    # interpolating 0.3 ms of jitter shifts each sample by up to 6 % of a step: the filtered signals
    # (10 Hz against the 200 Hz rate) move by ~1e-3 of their size, the parameters by as much
    np.testing.assert_allclose(got.beta, ref.beta, rtol=0, atol=2e-2 * np.abs(ref.beta).max())
    # 20 messages' time missing after 2.495 s
    gap = ns + np.where(np.arange(ns.size) >= 500, 100_000_000, 0)
    bag = bag_with_rosbags(tmp_path / "gap", log, cad.names(), stamps=gap)
    assert _bad(tmp_path, capsys,
                bag) == (
        "bag: topic /joint_states: a gap of 0.105 s after 2.495000000 s (its stamps' "
        "step is 0.005 s): messages dropped; cut the log there or record it again")


def test_identify_warns_of_a_log_that_hardly_excites_the_arm(tmp_path, capsys):
    """A 1-s simulated run (a slow slide along a wall) has full rank but hardly excites the arm:
    the command says which parameters are poorly determined; the hidden arm's exciting log says
    nothing."""
    assert main(["simulate", "--T", "1", "--out", str(tmp_path / "run.mcap"), "--quiet"]) == 0
    assert main(["identify", str(tmp_path / "run.mcap"), "--out", str(tmp_path / "a"),
                 "--quiet"]) == 0
    err = capsys.readouterr().err
    assert ("base parameters are poorly determined by" in err
            and "record an exciting trajectory" in err)
    assert main(["identify", str(DATA / "hidden_arm.mcap"), "--out", str(tmp_path / "b"),
                 "--quiet"]) == 0
    assert "poorly determined" not in capsys.readouterr().err
