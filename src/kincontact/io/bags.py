"""Joint logs as ROS 2 bags of ``sensor_msgs/msg/JointState`` messages (directories or standalone
``.mcap``/``.db3`` files), read and written with the ``rosbags`` package, no ROS installation needed."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, MissingDependencyError
from ..logs import JointLog
from .checks import joint_log
from .files import check_log_file, refuse_existing

__all__ = ["BAG_SUFFIXES", "is_bag", "load_joint_bag", "write_joint_state_bag", "write_joint_state_messages"]

#: File suffixes of standalone bag files.
BAG_SUFFIXES = (".mcap", ".db3")
_JOINT_STATE = "sensor_msgs/msg/JointState"


def is_bag(path: Path) -> bool:
    return (path.is_dir() and (path / "metadata.yaml").exists()) or path.suffix in BAG_SUFFIXES


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise MissingDependencyError("reading ROS 2 bags needs the 'rosbags' package: pip install 'kincontact[rosbag]'") from None
    return AnyReader, get_typestore(Stores.ROS2_HUMBLE)


def load_joint_bag(path: Path, topic: str | None) -> JointLog:
    check_log_file(path, directory=True)
    AnyReader, typestore = _rosbags()
    where = str(path)
    msgs: list[tuple[int, int, list[str], np.ndarray, np.ndarray]] = []
    vel_complete = True
    try:
        with AnyReader([path], default_typestore=typestore) as reader:
            js = sorted({c.topic for c in reader.connections if c.msgtype == _JOINT_STATE})
            if topic is None:
                if not js:
                    found = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
                    raise InputError(f"{where}: no {_JOINT_STATE} topic (the bag has: {', '.join(found) or 'no topics'})")
                if len(js) > 1:
                    raise InputError(f"{where}: several {_JOINT_STATE} topics ({', '.join(js)}); choose one with topic= / --topic")
                topic = js[0]
            elif topic not in js:
                raise InputError(f"{where}: no {_JOINT_STATE} topic {topic!r} (JointState topics: {', '.join(js) or 'none'})")
            conns = [c for c in reader.connections if c.topic == topic and c.msgtype == _JOINT_STATE]
            for k, (conn, recv_ns, raw) in enumerate(reader.messages(connections=conns)):
                msg: Any = reader.deserialize(raw, conn.msgtype)  # a sensor_msgs/JointState
                names = [str(x) for x in msg.name]
                pos = np.asarray(msg.position, dtype=float).reshape(-1)
                vel = np.asarray(msg.velocity, dtype=float).reshape(-1)
                if pos.size == 0:
                    continue  # a message without positions (e.g. efforts only)
                if pos.size != len(names):
                    raise InputError(f"{where}: {topic} message {k}: {len(names)} names but {pos.size} positions")
                if len(set(names)) != len(names):
                    raise InputError(f"{where}: {topic} message {k}: repeated joint names {names}")
                if vel.size not in (0, len(names)):
                    raise InputError(f"{where}: {topic} message {k}: {len(names)} names but {vel.size} velocities")
                if vel.size == 0:
                    vel_complete = False
                    vel = np.full(len(names), np.nan)
                stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
                msgs.append((stamp, int(recv_ns), names, pos, vel))
    except (InputError, MissingDependencyError):
        raise
    except Exception as exc:  # rosbags' reader errors, corrupt storage, undecodable messages
        raise InputError(f"{where}: cannot read as a ROS 2 bag ({type(exc).__name__}: {exc})") from None
    if not msgs:
        raise InputError(f"{where}: topic {topic} has no JointState messages with positions (m = 0)")
    use_recv = len(msgs) > 1 and all(m_[0] == 0 for m_ in msgs)  # publisher never set header.stamp
    # one row per distinct stamp; messages with the same stamp are merged (later values win)
    rows: dict[int, dict[str, tuple[float, float]]] = {}
    order: list[str] = []
    for stamp, recv_ns, names, pos, vel in sorted(msgs, key=lambda x: x[1] if use_recv else x[0]):
        row = rows.setdefault(recv_ns if use_recv else stamp, {})
        for j, nm in enumerate(names):
            if nm not in order:
                order.append(nm)
            row[nm] = (pos[j], vel[j])
    stamps = np.array(sorted(rows), dtype=np.int64)
    nq = len(order)
    P = np.full((len(stamps), nq), np.nan)
    V = np.full((len(stamps), nq), np.nan)
    col = {nm: j for j, nm in enumerate(order)}
    for i, s in enumerate(stamps):
        for nm, (p, v) in rows[int(s)].items():
            P[i, col[nm]] = p
            V[i, col[nm]] = v
    t = stamps.astype(float) / 1e9
    seen = np.isfinite(P)
    never = [order[j] for j in range(nq) if not seen[:, j].any()]
    if never:
        raise InputError(f"{where}: {topic}: joint(s) {', '.join(never)} never have a finite position")
    vel_complete = vel_complete and bool(np.all(np.isfinite(V) == seen))
    if not seen.all():
        # joints published in different messages (or with NaN): interpolate each joint linearly from
        # its own samples onto the union of stamps, keeping only the span every joint covers
        first = max(int(np.argmax(seen[:, j])) for j in range(nq))
        last = min(len(t) - 1 - int(np.argmax(seen[::-1, j])) for j in range(nq))
        if last < first:
            raise InputError(f"{where}: {topic}: the joints' sample spans do not overlap")
        keep = slice(first, last + 1)
        for j in range(nq):
            ok = seen[:, j]
            P[:, j] = np.interp(t, t[ok], P[ok, j])
            if vel_complete:
                V[:, j] = np.interp(t, t[ok], V[ok, j])
        t, P, V = t[keep], P[keep], V[keep]
    return joint_log(t, np.array(order, dtype=str), P, V if vel_complete else None, {}, f"{where} ({topic})")


def write_joint_state_messages(path: Path, messages, topic: str, storage: str) -> None:
    """Write ``(stamp_ns, names, positions, velocities | None)`` tuples as JointState messages to a new bag."""
    try:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise MissingDependencyError("writing ROS 2 bags needs the 'rosbags' package: pip install 'kincontact[rosbag]'") from None
    ts = get_typestore(Stores.ROS2_HUMBLE)
    JointState = ts.types[_JOINT_STATE]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
    try:
        writer = Writer(path, version=9, storage_plugin=plugin)
    except TypeError:  # rosbags < 0.10 has no version argument
        writer = Writer(path)  # pyright: ignore[reportCallIssue]  # the signature of rosbags < 0.10
        if storage != "sqlite3":
            raise MissingDependencyError("writing .mcap bags needs rosbags >= 0.10") from None
    empty = np.zeros(0)
    with writer:
        conn = writer.add_connection(topic, _JOINT_STATE, typestore=ts)
        for stamp, names, pos, vel in messages:
            stamp = int(stamp)
            sec, nsec = divmod(stamp, 1_000_000_000)
            msg = JointState(
                header=Header(stamp=Time(sec=int(sec), nanosec=int(nsec)), frame_id=""),
                name=[str(x) for x in names],
                position=np.ascontiguousarray(pos, dtype=np.float64),
                velocity=empty if vel is None else np.ascontiguousarray(vel, dtype=np.float64),
                effort=empty,
            )
            writer.write(conn, max(stamp, 0), ts.serialize_cdr(msg, _JOINT_STATE))


def write_joint_state_bag(
    path, log: JointLog, topic: str = "/joint_states", *, storage: str | None = None, overwrite: bool = False
) -> Path:
    """Write ``log`` as a ROS 2 bag of ``sensor_msgs/msg/JointState`` messages (one per sample).

    ``path`` is the bag directory (``storage`` ``"sqlite3"``, the default, or ``"mcap"``), or a file
    ending in ``.mcap`` for a standalone MCAP file. Stamps are ``round(t * 1e9)`` ns in ``header.stamp``
    and as the record time; velocities are written when ``log.qd`` is set. Needs ``rosbags``.
    """
    if not isinstance(log, JointLog):
        raise InputError(f"write_joint_state_bag: expected a JointLog, got {type(log).__name__}")
    path = Path(path)
    single = path.suffix.lower() == ".mcap"
    storage = storage or ("mcap" if single else "sqlite3")
    if storage not in ("sqlite3", "mcap") or (single and storage != "mcap"):
        raise InputError(f"write_joint_state_bag: storage must be 'sqlite3' or 'mcap' (and 'mcap' for a .mcap file), got {storage!r}")
    if not str(topic).startswith("/"):
        raise InputError(f"write_joint_state_bag: topic must start with '/', got {topic!r}")
    refuse_existing(path, overwrite)
    ns = np.round(log.t * 1e9).astype(np.int64)
    if np.any(np.diff(ns) <= 0):
        raise InputError("write_joint_state_bag: time stamps closer than 1 ns cannot be stored in a bag")
    msgs = (
        (ns[i], log.joint_names, log.q[i], None if log.qd is None else log.qd[i]) for i in range(log.m)
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}."))
    try:
        bag = tmpdir / (path.stem if single else path.name)
        write_joint_state_messages(bag, msgs, str(topic), storage)
        src = next(bag.glob("*.mcap")) if single else bag
        if path.exists():
            shutil.rmtree(path) if path.is_dir() else path.unlink()
        os.replace(src, path)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return path
