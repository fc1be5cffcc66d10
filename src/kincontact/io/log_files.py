"""Logs by file: the reader and writer chosen by the file's kind (``.npz``, ``.csv``, ROS 2 bag)."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..logs import FingertipLog, JointLog
from .bags import is_bag, load_joint_bag
from .csv_files import load_joint_csv, save_joint_csv
from .files import check_log_file
from .npz import fingertip_log_from_arrays, load_joint_npz, read_npz, save_joint_npz

__all__ = ["load_joint_log", "load_log", "save_joint_log"]

def load_joint_log(path, topic: str | None = None) -> JointLog:
    """Read a joint-level log: ``.npz``, ``.csv``, a ROS 2 bag directory or a standalone ``.mcap``/``.db3``.

    Formats in ``docs/formats.md``. ``topic`` picks the ``sensor_msgs/msg/JointState`` topic of a bag
    (needed only if the bag has several). Bags are read with the ``rosbags`` package, no ROS
    installation needed; ``header.stamp`` is the time, joints are matched by name in every message.
    """
    path = Path(path)
    check_log_file(path, directory=True)
    if is_bag(path):
        return load_joint_bag(path, topic)
    if topic is not None:
        raise InputError(f"{path}: topic= applies only to ROS 2 bags (a directory with metadata.yaml, or .mcap/.db3)")
    if path.suffix.lower() == ".csv":
        return load_joint_csv(path)
    if path.suffix.lower() == ".npz":
        return load_joint_npz(path)
    if path.is_dir():
        raise InputError(f"{path}: a directory without metadata.yaml is not a ROS 2 bag")
    raise InputError(f"{path}: unknown joint-log format {path.suffix!r} (expected .npz, .csv, .mcap, .db3 or a ROS 2 bag directory)")


def load_log(path, topic: str | None = None) -> FingertipLog | JointLog:
    """Read a fingertip log (an ``.npz`` with ``tip_pos``) or else a joint log (:func:`load_joint_log`)."""
    path = Path(path)
    check_log_file(path, directory=True)
    if path.suffix.lower() == ".npz" and path.is_file():
        a = read_npz(path)
        if "tip_pos" in a:
            if topic is not None:
                raise InputError(f"{path}: topic= applies only to ROS 2 bags")
            return fingertip_log_from_arrays(a, str(path))
    return load_joint_log(path, topic)


def save_joint_log(path, log: JointLog, overwrite: bool = False) -> Path:
    """Write a joint log as ``.npz`` (with ``true_*`` ground truth) or, by suffix, ``.csv`` (no truth)."""
    if not isinstance(log, JointLog):
        raise InputError(f"save_joint_log: expected a JointLog, got {type(log).__name__}")
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return save_joint_csv(path, log, overwrite)
    return save_joint_npz(path, log, overwrite)
