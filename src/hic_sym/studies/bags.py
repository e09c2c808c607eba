"""Runs and logs written as ROS 2 bags (one MCAP file each; rosbags' writer): a ``Log``'s joint
states and force (``write_bag``), a simulated or PIL run with its reference, hand and fault bits
(``write_run_bag``). ``studies.logs`` reads them back (``read_bag``), as it reads a lab's own.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from hic_sym.studies.logs import (
    FAULT,
    JOINT_STATE,
    PLANE_FRAME,
    POINT,
    RUN_TOPICS,
    WRENCH,
    Log,
    rosbags_modules,
)

__all__ = ["write_bag", "write_run_bag"]


def write_bag(path, log: Log, names, joint_states: str = "/joint_states", wrench: str = "/wrench",
              series: dict | None = None) -> None:
    """Write ``log`` as a ROS 2 bag in one MCAP file ``path`` (rosbags' rosbag2 writer, MCAP
    storage; Foxglove, PlotJuggler and ``read_bag`` open it): a ``JOINT_STATE`` message per sample
    on ``joint_states`` (the joints' ``names``, position q, velocity dq where the log has it, effort
    tau), and where the log has F_e a ``WRENCH`` on ``wrench`` (force x, y; frame ``PLANE_FRAME``),
    both stamped (header and record) with the log's times to the nanosecond. ``series``: more
    topics, {topic: (msgtype, values per sample)}: ``POINT`` (x, y per sample, frame
    ``PLANE_FRAME``) or ``FAULT`` (a whole number per sample, the record's time its stamp)."""
    _, Writer, StoragePlugin, store = rosbags_modules()
    path, names = Path(path), [str(v) for v in names]
    if path.suffix.lower() != ".mcap":
        raise ValueError(f"a bag is written as an .mcap file, got {str(path)!r}")
    if len(names) != log.n:
        raise ValueError(f"names: {len(names)} joint names for a {log.n}-joint log")
    T = store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    JointState, WrenchStamped = T[JOINT_STATE], T[WRENCH]
    Wrench, Vector3 = T["geometry_msgs/msg/Wrench"], T["geometry_msgs/msg/Vector3"]
    stamps = np.round(log.t * 1e9).astype(np.int64)
    empty = np.zeros(0)
    with tempfile.TemporaryDirectory(dir=path.parent, prefix=f".{path.stem}.") as tmp:
        bag = Path(tmp) / "bag"
        with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            js = writer.add_connection(joint_states, JOINT_STATE, typestore=store)
            wr = (writer.add_connection(wrench, WRENCH, typestore=store)
                  if log.F_e is not None else None)
            more = {topic: (writer.add_connection(topic, kind, typestore=store), kind,
                            np.asarray(v))
                    for topic, (kind, v) in (series or {}).items()}
            for k, ns in enumerate(stamps):
                header = Header(stamp=Time(sec=int(ns // 10**9), nanosec=int(ns % 10**9)),
                                frame_id="")
                msg = JointState(header=header, name=names, position=log.q[k].copy(),
                                 velocity=empty if log.dq is None else log.dq[k].copy(),
                                 effort=log.tau[k].copy())
                writer.write(js, int(ns), store.serialize_cdr(msg, JOINT_STATE))
                if wr is not None:
                    force = Vector3(x=float(log.F_e[k, 0]), y=float(log.F_e[k, 1]), z=0.0)
                    w = WrenchStamped(header=Header(stamp=header.stamp, frame_id=PLANE_FRAME),
                                      wrench=Wrench(force=force, torque=Vector3(x=0.0, y=0.0,
                                                                                z=0.0)))
                    writer.write(wr, int(ns), store.serialize_cdr(w, WRENCH))
                for conn, kind, v in more.values():
                    if kind == POINT:
                        point = T["geometry_msgs/msg/Point"](x=float(v[k, 0]), y=float(v[k, 1]),
                                                             z=0.0)
                        msg = T[POINT](header=Header(stamp=header.stamp, frame_id=PLANE_FRAME),
                                       point=point)
                    else:
                        msg = T[FAULT](data=int(v[k]))
                    writer.write(conn, int(ns), store.serialize_cdr(msg, kind))
        os.replace(bag / "bag.mcap", path)


def write_run_bag(path, r) -> None:
    """A simulated or PIL run (a ``SimResult``) as a ROS 2 bag ``path`` (``write_bag``): its joint
    states and the hand's force, the reference x_d and the hand x (``POINT``) and the fault bits
    (``FAULT``) on the ``RUN_TOPICS``, stamped with the run's simulated time."""
    r.need("x", "x_d", "fault")
    series = {RUN_TOPICS["reference"]: (POINT, r.x_d), RUN_TOPICS["hand"]: (POINT, r.x),
              RUN_TOPICS["fault"]: (FAULT, np.asarray(r.fault).astype(np.int64))}
    write_bag(path, Log.of_run(r), r.params.names(), RUN_TOPICS["joint_states"],
              RUN_TOPICS["wrench"], series)
