"""The public API of kincontact in one module: every name that ``import kincontact`` offers.

``kincontact/__init__.py`` loads this module on the first use of one of its names, so that
``import kincontact`` (and with it the command line's ``--help`` and its error messages) does not pay
for scipy.stats and the estimators (about 2 s) until they are used. Add public names here.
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
