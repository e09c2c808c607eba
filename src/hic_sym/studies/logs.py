"""Logs of an arm: ``Log`` (times, q, tau, and where recorded dq and the hand's force F_e), read
from CSV or from a ROS 2 bag (``read_log``, ``read_bag``), written as CSV (``Log.to_csv``) or as a
ROS 2 bag (``studies.bags.write_bag``), so that identification, a device's recording and a simulated
run share one representation.

A bag is read and written with the ``rosbags`` package (pure Python, no ROS install; the ``ros``
extra): a bag directory (``metadata.yaml`` beside its storage files) or one storage file, MCAP
(``.mcap``) or SQLite 3 (``.db3``). Its joints come from a ``sensor_msgs/msg/JointState`` topic
(name, position, velocity, effort), matched to the arm's joints by name (``ArmParams.names``, a
URDF's joint names) in whatever order each message lists them; the hand's force, where recorded,
from a ``geometry_msgs/msg/WrenchStamped`` topic: its force's x and y are F_e in the arm's plane
(the force the hand exerts on its environment, the axes of ``ArmParams.plane``; the frame
``bags.write_bag`` names ``hic_plane``). Times are the messages' header stamps, from the first
joint-state stamp.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hic_sym.layout import Layout

__all__ = ["Log", "read_log", "is_bag", "read_bag", "rosbags_modules", "JOINT_STATE", "WRENCH",
           "POINT", "FAULT", "PLANE_FRAME", "RUN_TOPICS"]

# how far (a fraction of the step) a sample's time may sit off the fitted fixed-rate grid
UNIFORM = 0.01
# t = t0 + k dt: a device's timestamps written to microseconds (or to 9 digits) are on the grid to
# far less; a dropped or doubled sample is a whole step off
JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH = "geometry_msgs/msg/WrenchStamped"
# the reference and the hand (x, y in the arm's plane; z = 0)
POINT = "geometry_msgs/msg/PointStamped"
FAULT = "std_msgs/msg/UInt32"  # the fault bits (docs/safety.md), stamped by the record's time
RUN_TOPICS = {"joint_states": "/joint_states", "wrench": "/wrench", "reference": "/reference",
              "hand": "/hand",
              "fault": "/fault"}  # the topics a run's bag holds (write_run_bag)
# the frame_id of the wrenches ``write_bag`` writes: the arm's plane's axes
PLANE_FRAME = "hic_plane"
BAG_SUFFIXES = (".mcap", ".db3")
# a bag's stamps more than this many of their fitted steps apart are a gap (messages dropped)
GAP = 1.5


@dataclass(frozen=True)
class Log:
    """A log at a fixed rate: times t (K, s), joint angles q (K x n, rad), joint torques tau (K x n,
    N m); where recorded, the joint velocities dq (K x n, rad/s; identification differentiates q
    instead, so that dq and ddq share one filter) and the force the hand exerts on its environment
    F_e (K x 2, N, in the arm's plane: its torques J^T F_e are part of tau)."""

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    dq: np.ndarray | None = None
    F_e: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float).reshape(-1)
        q, tau = (np.atleast_2d(np.asarray(getattr(self, k), dtype=float)) for k in ("q", "tau"))
        if q.shape != tau.shape or q.shape[0] != t.size:
            raise ValueError(f"log: q {q.shape}, tau {tau.shape} and t ({t.size},) do not match")
        extra = {}
        for name, cols in (("dq", q.shape[1]), ("F_e", 2)):
            v = getattr(self, name)
            if v is not None:
                v = np.atleast_2d(np.asarray(v, dtype=float))
                if v.shape != (t.size, cols):
                    raise ValueError(
                        f"log: {name} {v.shape} does not match t ({t.size},) and {cols} columns")
                extra[name] = v
        if t.size < 3:
            raise ValueError(f"log: {t.size} samples, need at least 3")
        bad = ~np.isfinite(np.column_stack([t, q, tau, *extra.values()])).all(axis=1)
        if bad.any():
            raise ValueError(f"log: row {int(np.argmax(bad)) + 1} holds a NaN or an infinity "
                             f"({int(bad.sum())} such rows)")
        dt = np.diff(t)
        if (dt <= 0.0).any():
            k = int(np.argmax(dt <= 0.0))
            raise ValueError(
                f"log: t does not increase: {t[k + 1]:.9g} s at row {k + 2} after "
                f"{t[k]:.9g} s at row {k + 1}")
        k_ = np.arange(t.size)
        step, t0 = np.polyfit(k_, t, 1)  # the fixed-rate grid that fits the timestamps
        off = np.abs(t - (t0 + step * k_))
        if off.max() > UNIFORM * step:
            k = int(np.argmax(off))
            raise ValueError(
                f"log: t is not at a fixed rate: row {k + 1} (t = {t[k]:.9g} s) "
                f"is {off[k]:.3g} s off the "
                f"grid of step {step:.6g} s (a dropped or repeated sample?)")
        for name, v in (("t", t), ("q", q), ("tau", tau), *extra.items()):
            object.__setattr__(self, name, v)

    @classmethod
    def of_run(cls, r) -> Log:
        """A simulated run's log (a ``SimResult``): t, q, tau, dq and F_e."""
        r.need("tau", "F_e")
        return cls(r.t, r.q, r.tau, r.dq, r.F_e)

    @property
    def n(self) -> int:
        return self.q.shape[1]

    @property
    def dt(self) -> float:
        """The sampling step (s): the fixed-rate grid's, fitted to every timestamp."""
        return float((self.t[-1] - self.t[0]) / (self.t.size - 1))

    def to_csv(self, path) -> None:
        """Write the log as CSV with the header ``t,q1..qn,tau1..taun``, then ``dq1..dqn`` and
        ``Fx,Fy`` where the log has them (doubles to 17 digits: read back exactly)."""
        n = self.n
        header = ["t"] + [f"q{i + 1}" for i in range(n)] + [f"tau{i + 1}" for i in range(n)]
        cols = [self.t, self.q, self.tau]
        if self.dq is not None:
            header, cols = header + [f"dq{i + 1}" for i in range(n)], cols + [self.dq]
        if self.F_e is not None:
            header, cols = header + ["Fx", "Fy"], cols + [self.F_e]
        np.savetxt(path, np.column_stack(cols), delimiter=",", header=",".join(header),
                   comments="", fmt="%.17g")


def is_bag(source) -> bool:
    """Whether ``source`` names a ROS 2 bag: a directory, or a file ending in .mcap or .db3."""
    if not isinstance(source, (str, Path)) or "\n" in str(source):
        return False
    path = Path(source)
    return path.is_dir() or path.suffix.lower() in BAG_SUFFIXES


def read_log(source, n: int, names=None, topic: str | None = None,
             wrench: str | None = None) -> Log:
    """A log from a ROS 2 bag (``is_bag``: ``read_bag`` with the joint ``names``, default
    ``joint1`` .. ``jointn``, the ``topic`` and the ``wrench`` topic), or from a CSV file (a path)
    or its text: a header naming the columns, then one row of numbers per sample. The columns ``t``,
    ``q1..qn`` and ``tau1..taun`` are needed, in any order; ``dq1..dqn`` and ``Fx,Fy`` (the hand's
    force) are read where present, other columns ignored (``hic-sym simulate``'s CSV is a log).
    ``ValueError`` on missing or repeated columns, a joint beyond the n-th, unparsable or NaN rows,
    or a time that is not at a fixed rate."""
    if is_bag(source):
        return read_bag(source, names or [f"joint{i + 1}" for i in range(n)], topic, wrench)
    text = Path(source).read_text() if isinstance(source,
                                                  Path) or "\n" not in str(source) else str(source)
    lines = text.strip().splitlines()
    got = [c.strip() for c in lines[0].split(",")] if lines else []
    want = ["t"] + [f"q{i + 1}" for i in range(n)] + [f"tau{i + 1}" for i in range(n)]
    missing = [c for c in want if c not in got]
    if missing:
        raise ValueError(
            f"log: the columns must include {','.join(want)} (a {n}-joint arm); missing "
            f"{', '.join(missing)} in {','.join(got) or 'nothing'}")
    beyond = [c for c in got if c in (f"q{n + 1}", f"tau{n + 1}")]
    twice = sorted({c for c in got if got.count(c) > 1})
    if beyond or twice:
        what = f"is beyond the arm's {n} joints" if beyond else "is repeated"
        raise ValueError(f"log: column {(beyond or twice)[0]} {what}")
    if len(lines) < 2:
        raise ValueError("log: no data rows after the header")
    rows = []
    for i, line in enumerate(lines[1:], start=2):  # file line numbers, the header being line 1
        try:
            vals = [float(v) for v in line.split(",")]
        except ValueError:
            raise ValueError(f"log: line {i} is not {len(got)} numbers: {line[:60]!r}") from None
        if len(vals) != len(got):
            raise ValueError(f"log: line {i} has {len(vals)} values, the header {len(got)}")
        rows.append(vals)
    data = np.array(rows)

    def cols(names_):
        return data[:, [got.index(c) for c in names_]] if all(c in got for c in names_) else None

    dq = cols([f"dq{i + 1}" for i in range(n)])
    F_e = cols(["Fx", "Fy"])
    if F_e is None and ("Fx" in got or "Fy" in got):
        raise ValueError(
            f"log: the hand's force needs both columns Fx and Fy, got only "
            f"{'Fx' if 'Fx' in got else 'Fy'}")
    columns = Layout.of(t=1, q=n, tau=n).split(want)  # (want's order)
    return Log(data[:, got.index("t")], cols(columns["q"]), cols(columns["tau"]), dq, F_e)


def _stamp(ns: int) -> str:
    return f"{ns // 10**9}.{ns % 10**9:09d} s"


def rosbags_modules():
    """rosbags' AnyReader, rosbag2 Writer, StoragePlugin and the ROS 2 type store (``ValueError``
    saying how to install it, if it is not)."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ValueError(
            "ROS 2 bags need the rosbags package: pip install 'hic_sym[ros]' "
            "(or pip install rosbags)") from None
    return AnyReader, Writer, StoragePlugin, get_typestore(Stores.ROS2_HUMBLE)


def _choose(topics: dict, asked: str | None, msgtype: str, flag: str) -> str | None:
    """The topic of ``msgtype``: ``asked``, else the bag's only one (None for a wrench without
    one)."""
    listing = ", ".join(f"{k} ({v})" for k, v in sorted(topics.items())) or "none"
    if asked is not None:
        if asked not in topics:
            raise ValueError(f"bag: no topic {asked!r} ({flag}); its topics: {listing}")
        if topics[asked] != msgtype:
            raise ValueError(f"bag: topic {asked!r} ({flag}) is {topics[asked]}, not {msgtype}")
        return asked
    found = sorted(k for k, v in topics.items() if v == msgtype)
    if len(found) == 1:
        return found[0]
    if not found and msgtype == WRENCH:
        return None
    what = (f"{len(found)} {msgtype} topics: choose one with {flag}" if found
            else f"no {msgtype} topic")
    raise ValueError(f"bag: {what}; its topics: {listing}")


def _increasing(topic: str, ns: np.ndarray) -> None:
    bad = np.flatnonzero(np.diff(ns) <= 0)
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"bag: topic {topic}: the header stamps do not increase: {_stamp(int(ns[k + 1]))} "
            f"(message {k + 2}) after {_stamp(int(ns[k]))}")


def _joint_rows(topic: str, msgs, names) -> tuple:
    """(stamps in ns, q, dq or None, tau) of the joint-state messages, columns in ``names``'
    order."""
    stamps, q, dq, tau, orders = [], [], [], [], {}
    for msg in msgs:
        ns = int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)
        key = tuple(msg.name)
        if key not in orders:
            lost = [j for j in names if j not in key]
            if lost:
                raise ValueError(
                    f"bag: topic {topic}: joint {lost[0]!r} of the arm is not in the "
                    f"message at {_stamp(ns)} (its joints: {', '.join(key) or 'none'})")
            orders[key] = [key.index(j) for j in names]
        idx = orders[key]
        for field in ("position", "effort"):
            if len(getattr(msg, field)) != len(key):
                k = len(getattr(msg, field))
                what = f"{k} values for {len(key)} names" if k else "empty"
                raise ValueError(f"bag: topic {topic}: {field} is {what} at {_stamp(ns)} "
                                 "(identification needs every joint's position and effort)")
        stamps.append(ns)
        q.append(np.asarray(msg.position, dtype=float)[idx])
        tau.append(np.asarray(msg.effort, dtype=float)[idx])
        dq.append(np.asarray(msg.velocity, dtype=float)[idx] if len(msg.velocity) == len(key)
                  else None)
    if not stamps:
        raise ValueError(f"bag: topic {topic} has no messages")
    return np.array(stamps, dtype=np.int64), np.array(q), None if any(v is None
            for v in dq) else np.array(dq), np.array(tau)


def read_bag(path, names, topic: str | None = None, wrench: str | None = None) -> Log:
    """The ``Log`` of a ROS 2 bag (the module docstring): the joint states of ``topic`` (default the
    bag's only ``JOINT_STATE`` topic), columns in the order of ``names`` (the arm's joint names), t
    from the first message's header stamp; F_e from the ``wrench`` topic (default the bag's only
    ``WRENCH`` topic, none if it has none; "none": not read), on the joint states' stamps (linearly
    interpolated where its own differ). ``ValueError``, one line, on a bag without the topic (naming
    its topics), a joint of ``names`` missing from a message (naming it), an empty position or
    effort, stamps that do not increase or a gap in them (naming the topic and the stamp), or what
    ``Log`` refuses. Jittered stamps are taken onto the grid they fit (``_on_grid``)."""
    AnyReader, _, _, store = rosbags_modules()
    names = [str(v) for v in names]
    if not Path(path).exists():
        raise ValueError("bag: cannot read it: no such file or folder")
    try:
        with AnyReader([Path(path)], default_typestore=store) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            js = _choose(topics, topic, JOINT_STATE, "--joint-states")
            wr = None if wrench == "none" else _choose(topics, wrench, WRENCH, "--wrench")

            def msgs(name):
                conns = [c for c in reader.connections if c.topic == name]
                return (reader.deserialize(raw, c.msgtype) for c, _,
                        raw in reader.messages(connections=conns))

            ns, q, dq, tau = _joint_rows(js, msgs(js), names)
            forces = [(int(m.header.stamp.sec) * 10**9 + int(m.header.stamp.nanosec),
                       m.wrench.force.x, m.wrench.force.y)
                      for m in (msgs(wr) if wr else ())]
    except Exception as exc:  # rosbags' own errors (a missing or unreadable bag) as one line
        if not type(exc).__module__.startswith("rosbags"):
            raise
        raise ValueError(f"bag: cannot read it: {exc}") from None
    _increasing(js, ns)
    F_e = None
    if wr:
        if not forces:
            raise ValueError(f"bag: topic {wr} has no messages")
        wns = np.array([f[0] for f in forces], dtype=np.int64)
        _increasing(wr, wns)
        F = np.array([f[1:] for f in forces], dtype=float)
        if wns.size != ns.size or (wns != ns).any():
            if wns[0] > ns[0] or wns[-1] < ns[-1]:
                raise ValueError(
                    f"bag: topic {wr}: its stamps ({_stamp(int(wns[0]))} to "
                    f"{_stamp(int(wns[-1]))}) do not "
                    f"cover the joint states' ({_stamp(int(ns[0]))} to {_stamp(int(ns[-1]))})")
            F = np.column_stack([np.interp((ns - ns[0]) * 1e-9, (wns - ns[0]) * 1e-9, F[:, j])
                                 for j in range(2)])
        F_e = F
    t, (q, tau, dq, F_e) = _on_grid(js, ns, (q, tau, dq, F_e))
    try:
        return Log(t, q, tau, dq, F_e)
    except ValueError as exc:
        raise ValueError(
            f"{exc} (topic {js}; t from its first stamp, {_stamp(int(ns[0]))})") from None


def _on_grid(topic: str, ns: np.ndarray, series) -> tuple:
    """A bag's samples on the fixed-rate grid its stamps fit: a recorder's stamps jitter (a fraction
    of a step; ``Log`` takes them as they are within ``UNIFORM`` of a step), so each series is
    interpolated linearly onto t0 + k dt, dt their mean step; stamps more than ``GAP`` steps apart
    are messages dropped: ValueError naming the topic and the stamp."""
    t = (ns - ns[0]) * 1e-9
    if t.size < 2:
        return t, series
    steps = np.diff(t)
    dt = float(np.median(steps))
    k = int(np.argmax(steps))
    if steps[k] > GAP * dt:
        raise ValueError(
            f"bag: topic {topic}: a gap of {steps[k]:.6g} s after {_stamp(int(ns[k]))} (its "
            f"stamps' step is {dt:.6g} s): messages dropped; cut the log there or record it again")
    dt = float(t[-1] / (t.size - 1))
    grid = dt * np.arange(t.size)
    if np.abs(t - grid).max() <= UNIFORM * dt:
        return t, series
    grid[-1] = min(grid[-1], t[-1])  # rounding: the last point within the stamps
    return grid, tuple(None if v is None else np.column_stack(
        [np.interp(grid, t, v[:, j]) for j in range(v.shape[1])])
                       for v in series)
