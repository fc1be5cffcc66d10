"""kincontact: contact points, normals and object motion in multi-fingered grasps from joint angles and
velocities alone (Haidacher & Hirzinger 2002, extended).

Conventions (frames, twists (v, ω), units, surface parameters): ``docs/conventions.md`` and
:mod:`kincontact.conventions`. Heavy parts (Pinocchio, MuJoCo, ROS 2 bags) are imported lazily.
"""

from ._version import __version__ as __version__
from .contact import ContactType as ContactType
from .contact import adjoint as adjoint
from .contact import contact_jacobian as contact_jacobian
from .contact import free_basis as free_basis
from .contact import rolling_rates as rolling_rates
from .errors import IdentificationError as IdentificationError
from .errors import InputError as InputError
from .errors import KinContactError as KinContactError
from .errors import MissingDependencyError as MissingDependencyError
from .errors import ModelError as ModelError
from .hands import Hand as Hand
from .identify import IdentificationResult as IdentificationResult
from .identify import IdentifyOptions as IdentifyOptions
from .identify import Status as Status
from .identify import identify as identify
from .landscape import Landscape as Landscape
from .landscape import landscape as landscape
from .logs import FingertipLog as FingertipLog
from .logs import JointLog as JointLog
from .observer import Estimate as Estimate
from .observer import Observer as Observer
from .observer import ObserverOptions as ObserverOptions
from .observer import ObserverResult as ObserverResult
from .observer import observe as observe
from .scene import Scene as Scene
from .solvability import solvability as solvability
from .surfaces import Capsule as Capsule
from .surfaces import Ellipsoid as Ellipsoid
from .surfaces import ImplicitSurface as ImplicitSurface
from .surfaces import Sphere as Sphere
from .surfaces import Surface as Surface
from .synthetic import synthetic_log as synthetic_log
from .window import WindowOptions as WindowOptions
from .window import estimate_window as estimate_window

__all__ = [
    "__version__",
    "ContactType",
    "adjoint",
    "contact_jacobian",
    "free_basis",
    "rolling_rates",
    "KinContactError",
    "InputError",
    "ModelError",
    "MissingDependencyError",
    "IdentificationError",
    "Hand",
    "identify",
    "IdentifyOptions",
    "IdentificationResult",
    "Status",
    "landscape",
    "Landscape",
    "FingertipLog",
    "JointLog",
    "Observer",
    "ObserverOptions",
    "ObserverResult",
    "Estimate",
    "observe",
    "estimate_window",
    "WindowOptions",
    "Scene",
    "solvability",
    "Surface",
    "Sphere",
    "Ellipsoid",
    "Capsule",
    "ImplicitSurface",
    "synthetic_log",
    "load_hand",
]


def load_hand(*args, **kwargs):
    """Load a hand by name or from a URDF/MJCF model (see :func:`kincontact.models.load_hand`)."""
    from .models import load_hand as _load

    return _load(*args, **kwargs)
