"""Files in and out: fingertip logs, joint logs (npz, csv, ROS 2 bags), scenes (toml), results (npz).

Every format, array, shape, unit and frame is described in ``docs/formats.md``; the frame and twist
conventions in ``docs/conventions.md``. Every reader validates what it reads and raises
:class:`~kincontact.errors.InputError` with one message that names the file and the array (or finger,
or column) at fault. Writers never overwrite an existing file unless asked (``overwrite=True``) and
write through a temporary file in the target directory that is renamed into place
(:func:`~kincontact.io.files.atomic_write`), so an error never leaves a half-written or destroyed file behind.

Modules, one per format: :mod:`~kincontact.io.npz` (fingertip / joint logs and results as ``.npz``),
:mod:`~kincontact.io.csv_files` (joint logs as CSV), :mod:`~kincontact.io.bags` (ROS 2 bags),
:mod:`~kincontact.io.scenes` (scene ``.toml``), :mod:`~kincontact.io.log_files` (the format chosen by the
file), :mod:`~kincontact.io.files` (the checks every reader makes before it reads, within
:data:`MAX_LOG_BYTES` / :data:`MAX_TOML_BYTES`, and the atomic writer) and :mod:`~kincontact.io.checks`
(validation shared by the readers). Joint velocities from logged angles are signal processing, not a
file format: :mod:`kincontact.signals`.

Readers also check that the values are plausible in SI units (sample intervals, joint angles, tip sizes,
...; ``docs/formats.md``): a likely slip of units raises :class:`~kincontact.errors.InputError` naming it,
unless the checks are switched off with :func:`plausibility_checks` (``--no-plausibility-check``).
"""

from .._validate import JOINT_LIMIT_MARGIN, plausibility_checks
from .bags import write_joint_state_bag
from .checks import TRUTH_PREFIX, check_tip_sizes
from .csv_files import VEL_SUFFIX
from .files import MAX_LOG_BYTES, MAX_TOML_BYTES, atomic_write, check_input_file, read_toml
from .log_files import load_joint_log, load_log, save_joint_log
from .npz import load_fingertip_log, read_npz, save_arrays, save_fingertip_log
from .scenes import load_scene, match_scene, save_scene

__all__ = [
    "load_fingertip_log",
    "save_fingertip_log",
    "load_joint_log",
    "save_joint_log",
    "load_log",
    "write_joint_state_bag",
    "load_scene",
    "save_scene",
    "match_scene",
    "save_arrays",
    "check_input_file",
    "check_tip_sizes",
    "read_npz",
    "atomic_write",
    "read_toml",
    "plausibility_checks",
    "MAX_LOG_BYTES",
    "MAX_TOML_BYTES",
    "JOINT_LIMIT_MARGIN",
    "TRUTH_PREFIX",
    "VEL_SUFFIX",
]
