"""kincontact: contact points, normals and object motion in multi-fingered grasps from joint angles and
velocities alone (Haidacher & Hirzinger 2002, extended).

Conventions (frames, twists (v, ω), units, surface parameters): ``docs/conventions.md``. Heavy parts
(Pinocchio, MuJoCo, ROS 2 bags) are imported lazily.
"""

import importlib
import sys
import types

from ._version import __version__ as __version__

# Public name -> the submodule that defines it. The names are loaded on first use (PEP 562), so that
# ``import kincontact`` -- and the command line's --help and error messages -- do not pay seconds for
# scipy.stats, numba and the estimators before they are needed. Add public names here.
_PUBLIC = {
    "ContactType": "contact",
    "adjoint": "contact",
    "contact_jacobian": "contact",
    "free_basis": "contact",
    "rolling_rates": "contact",
    "KinContactError": "errors",
    "InputError": "errors",
    "ModelError": "errors",
    "MissingDependencyError": "errors",
    "IdentificationError": "errors",
    "Hand": "hands.base",
    "identify": "identify",
    "IdentifyOptions": "identify",
    "IdentificationResult": "identify",
    "Outcome": "identify",
    "Status": "solver",
    "LMOptions": "solver",
    "LMResult": "solver",
    "minimize": "solver",
    "landscape": "landscape",
    "Landscape": "landscape",
    "FingertipLog": "logs",
    "JointLog": "logs",
    "Observer": "observer",
    "ObserverOptions": "observer",
    "ObserverResult": "result",
    "InitInfo": "result",
    "Estimate": "observer",
    "observe": "observer",
    "Tracker": "tracker",
    "TrackerOptions": "tracker",
    "estimate_window": "window",
    "WindowOptions": "window",
    "estimate_joint_log": "pipeline",
    "PipelineOptions": "pipeline",
    "cross_check": "crosscheck",
    "CrossCheckOptions": "crosscheck",
    "reversed_log": "crosscheck",
    "estimate_joint_noise": "noise",
    "JointNoise": "noise",
    "Scene": "scene",
    "solvability": "solvability",
    "Surface": "surfaces",
    "Sphere": "surfaces",
    "Ellipsoid": "surfaces",
    "Capsule": "surfaces",
    "ImplicitSurface": "surfaces",
    "synthetic_log": "synthetic",
    "load_hand": "hands.models",
}

__all__ = ["__version__", *_PUBLIC]  # pyright: ignore[reportUnsupportedDunderAll]  # names loaded by __getattr__


def __getattr__(name: str):
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later look-ups are plain attribute reads
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))


class _Package(types.ModuleType):
    """The package's module type: importing a submodule that shares its name with a public function
    (``kincontact.identify``, ``kincontact.landscape``, ...) must not replace the function by the module,
    which the import system would otherwise do by setting the package attribute."""

    def __setattr__(self, name: str, value) -> None:
        if name in _PUBLIC and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
