"""The ``kincontact`` command line: identify, landscape, observe, demo, validate.

Every error that comes from the input (a :class:`~kincontact.errors.KinContactError` or an
``OSError`` on a file) is printed as one line ``kincontact: error: <message>`` on stderr and the
command exits with status 2 (as argparse does for usage errors); a traceback means a bug. Commands that
write files refuse to replace existing ones unless given ``--overwrite``. Angles on the command line
are in degrees, everything else in SI units. File formats: ``docs/formats.md``.

The computational modules (and with them scipy, matplotlib, Pinocchio, MuJoCo) are imported inside
each command, so ``kincontact --help`` and the errors on bad arguments or missing files come in a
fraction of a second. Inputs are checked before anything is computed: files must be regular files (or
bag directories) within the size limits of ``docs/formats.md``, values plausible in SI units (a likely
slip of units is named; ``--no-plausibility-check`` goes on regardless), outputs must not exist unless
``--overwrite``.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from .._validate import MAX_JOINT_VELOCITY, plausibility_checks
from ..errors import InputError, KinContactError

__all__ = ["main", "build_parser"]

PROG = "kincontact"

#: Largest ``landscape --resolution`` (grid points per axis; the grid has its square).
MAX_RESOLUTION = 1000
#: Most samples ``identify`` (and a landscape centred by it) takes: a batch over every sample needs
#: about 40 kB per sample for three fingers (2 GB at the limit); decimate longer logs.
MAX_BATCH_SAMPLES = 50_000
#: Largest joint-angle noise std (rad) the options accept: beyond it angles carry no information.
MAX_JOINT_NOISE = 1.0
BACKEND_CHOICES = ("auto", "pinocchio", "mujoco")


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def _bounded(value: float | None, opt: str, upper: float, unit: str) -> float | None:
    """``value`` if ``None`` or in ``(0, upper]``, else an InputError naming the option."""
    if value is None:
        return None
    if not math.isfinite(value) or value <= 0 or value > upper:
        raise InputError(f"{opt}: expected a positive number up to {upper:g} {unit}, got {value!r}")
    return float(value)


def _batch_size(log, what: str) -> None:
    if log.m > MAX_BATCH_SAMPLES:
        raise InputError(
            f"{what} takes at most {MAX_BATCH_SAMPLES} samples (a batch over all of them), the log has {log.m}; "
            "decimate it (every k-th sample) or cut it"
        )


def _degrees_list(text: str | None, what: str, n: int | None = None, pairs: bool = True) -> np.ndarray | None:
    """Parse ``"a,b,c,..."`` (degrees) into radians, shape ``(n, 2)`` if ``pairs``."""
    if text is None:
        return None
    try:
        vals = np.array([float(x) for x in text.replace(";", ",").split(",") if x.strip()], dtype=float)
    except ValueError:
        raise InputError(f"{what}: expected comma-separated numbers in degrees, got {text!r}") from None
    if vals.size == 0 or not np.all(np.isfinite(vals)):
        raise InputError(f"{what}: expected comma-separated finite numbers in degrees, got {text!r}")
    if not pairs:
        return np.radians(vals)
    if n is not None and vals.size != 2 * n:
        raise InputError(f"{what}: expected {2 * n} values (longitude, colatitude for each of {n} fingers), got {vals.size}")
    if vals.size % 2:
        raise InputError(f"{what}: expected pairs (longitude, colatitude), got {vals.size} values")
    return np.radians(vals).reshape(-1, 2)


def _refuse_file(path: Path, overwrite: bool, suffixes: tuple[str, ...] | None = None) -> None:
    """Refuse an output path that exists (unless ``overwrite``), is a directory, or lacks one of ``suffixes``."""
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise InputError(f"--out: expected a file name ending in {' or '.join(suffixes)}, got {str(path)!r}")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a file path")
    if (path.exists() or path.is_symlink()) and not overwrite:
        raise InputError(f"{path} exists; pass --overwrite")


def _refuse_dir(path: Path, overwrite: bool) -> None:
    if path.exists() and not path.is_dir():
        raise InputError(f"{path}: exists and is not a directory")
    if path.is_dir() and any(path.iterdir()) and not overwrite:
        raise InputError(f"{path} exists and is not empty; pass --overwrite")


def _fingers(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [x.strip() for x in text.split(",") if x.strip()]
    if not names or not all(x.isprintable() for x in names):
        raise InputError(f"--fingers: expected comma-separated finger names, got {text!r}")
    if len(set(names)) != len(names):
        raise InputError(f"--fingers: repeated names in {text!r}")
    return names


def _select(obj, names, what: str):
    missing = [f for f in names if f not in obj.finger_names]
    if missing:
        raise InputError(f"--fingers: {', '.join(missing)} not among the {what}'s fingers ({', '.join(obj.finger_names)})")
    return obj.select(names)


def _load_hand(args):
    """The hand of ``--hand`` / ``--model`` / ``--tips`` / ``--backend`` (:func:`kincontact.hands.models.load_hand`)."""
    if args.tips is not None and args.hand is not None:
        raise InputError("--tips goes with --model, or alone when the tips file names the model (not with --hand)")
    if args.hand is None and args.model is None and args.tips is None:
        raise InputError(
            "give --hand NAME (--hand list: the known hands), --model FILE --tips TIPS.toml, or --tips TIPS.toml naming its model"
        )
    from ..hands.models import load_hand

    kw = {"backend": args.backend} if args.backend is not None else {}
    return load_hand(name=args.hand, model=args.model, tips=args.tips, **kw)


def _hand_fingers(hand, names):
    """``--fingers`` names → the hand's finger names (aliases such as ``thumb`` resolved by the models module)."""
    if names is None or not getattr(hand, "finger_aliases", None):
        return names
    from ..hands.models import resolve_fingers

    return resolve_fingers(hand, names)


class _HandAction(argparse.Action):
    """``--hand NAME``; ``--hand`` alone or ``--hand list`` prints the known hands and exits."""

    def __call__(self, parser, namespace, values, option_string=None):
        if values is None or values == "list":
            from ..hands.models import describe_hands

            print(describe_hands())
            parser.exit(0)
        setattr(namespace, self.dest, values)


def _fingertip_scene(args):
    """The (fingertip log, scene) pair for identify/landscape (fingertip-level log + scene file)."""
    from ..io.npz import load_fingertip_log
    from ..io.scenes import load_scene, match_scene

    log = load_fingertip_log(args.log)
    scene = load_scene(args.scene)
    names = _fingers(getattr(args, "fingers", None))
    if names is not None:
        scene = _select(scene, names, "scene")
        log = _select(log, names, "log")
    return match_scene(log, scene), scene


def _print(text) -> None:
    if text is not None and str(text) != "":
        print(str(text))


# --------------------------------------------------------------------------------------------
# commands
# --------------------------------------------------------------------------------------------
def cmd_identify(args) -> int:
    from ..io.npz import save_arrays

    out = Path(args.out)
    _refuse_file(out, args.overwrite)
    log, scene = _fingertip_scene(args)
    _batch_size(log, "identify")
    u0 = _degrees_list(args.u0, "--u0", scene.n)
    from ..identify import identify  # heavy (scipy): once the inputs are checked

    res = identify(log, scene, u0=u0)
    save_arrays(out, res.to_arrays(), overwrite=args.overwrite)
    _print(res.summary())
    return 0


def cmd_landscape(args) -> int:
    from .plots import IMAGE_SUFFIXES

    out = Path(args.out)
    _refuse_file(out, args.overwrite, IMAGE_SUFFIXES)
    kw = {}
    if args.span is not None:
        if not np.isfinite(args.span) or not 0 < args.span <= 180:
            raise InputError(f"--span: expected a positive angle up to 180 degrees, got {args.span!r}")
        kw["span"] = float(np.radians(args.span))
    if args.resolution is not None:
        if not 2 <= args.resolution <= MAX_RESOLUTION:
            raise InputError(f"--resolution: expected an integer from 2 to {MAX_RESOLUTION}, got {args.resolution}")
        kw["resolution"] = int(args.resolution)
    log, scene = _fingertip_scene(args)
    kw["center"] = _degrees_list(args.center, "--center", scene.n)
    if kw["center"] is None:
        _batch_size(log, "landscape without --center (it identifies the centre first)")
    from .plots import run_landscape  # heavy (scipy): once the inputs are checked

    _print(run_landscape(log, scene, out, overwrite=args.overwrite, **kw))
    return 0


def cmd_observe(args) -> int:
    from ..io.log_files import load_log
    from ..io.npz import save_arrays
    from ..io.scenes import load_scene, match_scene
    from ..logs import FingertipLog, JointLog
    from ..pipeline import PipelineOptions, estimate_fingertip_log, joint_fingertip_log
    from ..scene import Scene

    out = Path(args.out)
    _refuse_file(out, args.overwrite)
    if args.scene is not None and (args.tips is not None or args.backend is not None):
        raise InputError("--tips and --backend go with --hand / --model, not with --scene")
    if args.joint_noise is not None and args.velocity_noise is not None:
        raise InputError("give --joint-noise or --velocity-noise, not both")
    _bounded(args.joint_noise, "--joint-noise", MAX_JOINT_NOISE, "rad")
    _bounded(args.velocity_noise, "--velocity-noise", MAX_JOINT_VELOCITY, "rad/s")
    _bounded(args.cutoff, "--cutoff", 1e6, "Hz")
    names = _fingers(args.fingers)
    log = load_log(args.log, topic=args.topic)
    noise_model = None

    if args.scene is not None:
        if not isinstance(log, FingertipLog):
            raise InputError(
                f"{args.log}: --scene needs a fingertip-level log (an .npz with tip_pos); for joint logs use --hand or --model"
            )
        if args.joint_noise is not None or args.velocity_noise is not None or args.cutoff is not None:
            raise InputError("--joint-noise, --velocity-noise and --cutoff apply to joint-level logs (with --hand / --model)")
        scene = load_scene(args.scene)
        flog = log
    else:
        hand = _load_hand(args)
        names = _hand_fingers(hand, names)
        if isinstance(log, JointLog):
            # the pipeline checks the hints against the log and estimates the noise not given (kincontact.noise)
            hints = PipelineOptions(joint_noise=args.joint_noise, velocity_noise=args.velocity_noise, cutoff=args.cutoff)
            flog, noise_model = joint_fingertip_log(hand, log, hints)
        else:
            if args.joint_noise is not None or args.velocity_noise is not None or args.cutoff is not None:
                raise InputError("--joint-noise, --velocity-noise and --cutoff apply to joint-level logs")
            flog = log
        scene = Scene(tuple(hand.finger_names), tuple(hand.surfaces), "rolling_twist")  # pyright: ignore[reportArgumentType]  # one type for all
    if names is not None:
        scene = _select(scene, names, "scene")
        flog = _select(flog, names, "log")
    flog = match_scene(flog, scene)
    u0 = _degrees_list(args.u0, "--u0", scene.n)
    # the estimators (and scipy.stats) are imported once the inputs have been read and checked
    res = estimate_fingertip_log(flog, scene, args.method, u0=u0, progress=sys.stderr.isatty(), cross_check=not args.no_cross_check)
    if noise_model is not None:
        res.init["noise"] = noise_model.describe()
    arrays = dict(res.to_arrays())
    arrays.setdefault("finger_names", np.array(scene.finger_names, dtype=str))
    save_arrays(out, arrays, overwrite=args.overwrite)
    _print(res.summary())
    return 0


def cmd_view(args) -> int:
    from .resultplots import load_result

    out = Path(args.out)
    _refuse_file(out, args.overwrite)
    if args.topic is not None and args.log is None:
        raise InputError("--topic is used with --log")
    result = load_result(args.result)  # cheap checks first, the hand (backend imports) last
    log = None
    if args.log is not None:
        from ..io.log_files import load_log

        log = load_log(args.log, topic=args.topic)
    hand = _load_hand(args)
    from .view import render_view

    _print(render_view(result, out, hand, log=log, overwrite=args.overwrite))
    return 0


def cmd_plot(args) -> int:
    from .resultplots import load_result, plot_result

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a directory")
    paths = plot_result(load_result(args.result), out, overwrite=args.overwrite)
    _print(f"plot: {len(paths)} figures in {out}: {', '.join(p.name for p in paths)}")
    return 0


def _run_dir_command(args, fn) -> int:
    out = Path(args.out)
    _refuse_dir(out, args.overwrite)
    kw = {"overwrite": args.overwrite, "quick": args.quick}
    if args.noise is not None:
        if not np.isfinite(args.noise) or args.noise < 0:
            raise InputError(f"--noise: expected an angle >= 0 in rad, got {args.noise!r}")
        if args.noise > MAX_JOINT_NOISE:
            raise InputError(f"--noise: expected an angle up to {MAX_JOINT_NOISE:g} rad, got {args.noise!r}")
        kw["noise"] = float(args.noise)
    _print(fn(out, **kw))
    return 0


def cmd_demo(args) -> int:
    from .demo import run_demo

    return _run_dir_command(args, run_demo)


def cmd_validate(args) -> int:
    if getattr(args, "matrix", False):  # the scenario matrix (kincontact.sim.matrix)
        from ..sim.matrix import run_matrix_cli

        if args.noise is not None:
            raise InputError("--noise does not apply with --matrix (the matrix's cells set their noise levels; choose cells with --cells)")
        _refuse_dir(Path(args.out), args.overwrite)
        _print(run_matrix_cli(args.out, quick=args.quick, seeds=args.seeds, cells=args.cells, overwrite=args.overwrite))
        return 0
    if getattr(args, "seeds", None) is not None or getattr(args, "cells", None) is not None:
        raise InputError("--seeds and --cells apply with --matrix only")
    from ..sim.reports import run_validation

    return _run_dir_command(args, run_validation)


# --------------------------------------------------------------------------------------------
# parser
# --------------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2 (argparse's default status)
        self.print_usage(sys.stderr)
        self.exit(2, f"{PROG}: error: {' '.join(str(message).split())}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``kincontact`` command."""
    p = _Parser(
        prog=PROG,
        description="Contact points of multi-fingered grasps from fingertip or joint motion (docs/formats.md for the files).",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    def out_opts(sp, what="RESULT.npz"):
        sp.add_argument("--out", required=True, metavar=what, help="output file")
        sp.add_argument("--overwrite", action="store_true", help="replace an existing output")
        sp.add_argument(
            "--no-plausibility-check",
            action="store_true",
            help="go on although values look like a slip of units (degrees, milliseconds, millimetres; docs/formats.md)",
        )

    def hand_opts(sp, scene: bool = False, came_from: str = ""):
        """The hand options read by :func:`_load_hand`: one of --hand / --model (or --scene, for commands that
        also take fingertip-level logs), with --tips and --backend."""
        g = sp.add_mutually_exclusive_group()
        if scene:
            g.add_argument("--scene", metavar="SCENE.toml", help="scene file (fingertip-level logs)")
        g.add_argument(
            "--hand", metavar="NAME", nargs="?", action=_HandAction, help=f"a known hand{came_from} (--hand list: the known hands)"
        )
        g.add_argument("--model", metavar="FILE", help=f"a hand model file (URDF/MJCF){came_from}, with --tips")
        sp.add_argument(
            "--tips",
            metavar="TIPS.toml",
            help="fingertip frames and surfaces for --model (alone if it names the model; --model wins over its 'model')",
        )
        sp.add_argument(
            "--backend",
            choices=BACKEND_CHOICES,
            help="kinematics of --hand / --model: auto (default: MJCF with MuJoCo, URDF with Pinocchio), pinocchio or mujoco",
        )

    u0_help = "initial contacts: longitude,colatitude per finger in degrees, e.g. '0,60,180,60'"

    s = sub.add_parser("identify", help="identify contact points from a fingertip log (batch)")
    s.add_argument("log", metavar="LOG.npz", help="fingertip log")
    s.add_argument("--scene", required=True, metavar="SCENE.toml")
    out_opts(s)
    s.add_argument("--fingers", metavar="a,b,c", help="use only these fingers")
    s.add_argument("--u0", metavar="DEG,...", help=u0_help)
    s.set_defaults(func=cmd_identify)

    s = sub.add_parser("landscape", help="plot the identification cost over the contact parameters")
    s.add_argument("log", metavar="LOG.npz", help="fingertip log")
    s.add_argument("--scene", required=True, metavar="SCENE.toml")
    out_opts(s, "PLOT.png")
    s.add_argument("--fingers", metavar="a,b,c", help="use only these fingers")
    s.add_argument("--center", metavar="DEG,...", help="centre of the plot: longitude,colatitude per finger in degrees")
    s.add_argument("--span", type=float, metavar="DEG", help="width of the plotted range in degrees")
    s.add_argument("--resolution", type=int, metavar="N", help="grid points per axis")
    s.set_defaults(func=cmd_landscape)

    s = sub.add_parser("observe", help="track contact points over a log (moving-horizon estimator or observer)")
    s.add_argument("log", metavar="LOG", help="fingertip .npz, or joint log (.npz with q, .csv, ROS 2 bag directory, .mcap)")
    hand_opts(s, scene=True)
    out_opts(s)
    s.add_argument("--fingers", metavar="a,b,c", help="use only these fingers")
    s.add_argument("--u0", metavar="DEG,...", help=u0_help)
    s.add_argument("--topic", metavar="T", help="JointState topic of a bag (if it has several)")
    s.add_argument("--cutoff", type=float, metavar="HZ", help="low-pass cutoff for joint velocities derived from angles (default: none)")
    s.add_argument("--joint-noise", type=float, metavar="RAD", help="joint-angle noise std (rad), for logs without velocities")
    s.add_argument("--velocity-noise", type=float, metavar="RAD/S", help="joint-velocity noise std (rad/s), for logs with velocities")
    s.add_argument(
        "--method",
        choices=("window", "observer"),
        default="window",
        help="window: moving-horizon estimator (default; the accurate one on real, soft contacts); "
             "observer: the streaming observer of the paper's section 4 (one sample per cycle)",
    )
    s.add_argument(
        "--no-cross-check",
        action="store_true",
        help="skip the second run on the log played backwards that calibrates the uncertainty (half the time; "
             "the estimator's own covariances, which are too small where its model does not fit)",
    )
    s.set_defaults(func=cmd_observe)

    s = sub.add_parser("view", help="write a 3-D view of a result (one HTML file, opens offline in a browser)")
    s.add_argument("result", metavar="RESULT.npz", help="result of kincontact observe")
    hand_opts(s, came_from=" the result came from")
    s.add_argument(
        "--log",
        metavar="LOG",
        help="the log the result came from (joint or fingertip log): tip poses "
             "and finger chains; without it the tips are placed from the contacts",
    )
    s.add_argument("--topic", metavar="T", help="JointState topic of a bag --log (if it has several)")
    out_opts(s, "VIEW.html")
    s.set_defaults(func=cmd_view)

    s = sub.add_parser("plot", help="write time-series figures (PNG) of a result")
    s.add_argument("result", metavar="RESULT.npz", help="result of kincontact observe")
    s.add_argument("--out", required=True, metavar="DIR", help="output directory")
    s.add_argument("--overwrite", action="store_true", help="replace existing figures")
    s.set_defaults(func=cmd_plot)

    for name, func, default, help_ in (
        ("demo", cmd_demo, "out/demo", "run the end-to-end demo (simulated grasps, figures)"),
        ("validate", cmd_validate, "out/validate", "validate against a physics simulation"),
    ):
        s = sub.add_parser(name, help=help_)
        s.add_argument("--out", default=default, metavar="DIR", help=f"output directory (default {default})")
        s.add_argument("--overwrite", action="store_true", help="replace existing outputs")
        s.add_argument("--quick", action="store_true", help="a short run (for smoke tests)")
        s.add_argument("--noise", type=float, metavar="RAD", help="joint-angle noise std in rad")
        if name == "validate":
            s.add_argument(
                "--matrix", action="store_true", help="run the scenario matrix (kincontact.sim.matrix; about an hour, --quick: minutes)"
            )
            s.add_argument("--seeds", metavar="S,...", help="with --matrix: seeds (default 0-9; 0-4 tuning, 5-9 held out)")
            s.add_argument("--cells", metavar="NAME,...", help="with --matrix: cell names (default: all)")
        s.set_defaults(func=func)
    return p


def main(argv=None) -> int:
    """Run the command line; returns the exit status (0 success, 2 bad input or usage)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    def one_line_warning(message, category, filename, lineno, file=None, line=None):
        print(f"{PROG}: warning: {' '.join(str(message).split())}", file=sys.stderr)

    try:
        with warnings.catch_warnings(), plausibility_checks(not getattr(args, "no_plausibility_check", False)):
            warnings.showwarning = one_line_warning
            return int(args.func(args) or 0)
    except (KinContactError, OSError) as exc:
        msg = " ".join(str(exc).split()) or type(exc).__name__
        # names from files or argv may carry undecodable bytes (surrogates): print them escaped
        msg = msg.encode("utf-8", "backslashreplace").decode("utf-8")
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
