"""kincontact: contact points, normals and object motion in multi-fingered grasps from joint angles and
velocities alone (Haidacher & Hirzinger 2002, extended).

Conventions (frames, twists (v, ω), units, surface parameters): ``docs/conventions.md`` and
:mod:`kincontact.conventions`. Heavy parts (Pinocchio, MuJoCo, ROS 2 bags) are imported lazily.
"""

from typing import TYPE_CHECKING

from ._version import __version__ as __version__

if TYPE_CHECKING:  # type checkers and IDEs see every public name
    from .api import *  # noqa: F403


def __getattr__(name: str):
    # The public names live in kincontact.api, imported on first use (PEP 562): ``import kincontact``
    # stays cheap, and the command line starts without loading scipy.stats and the estimators.
    if name == "api":  # the submodule itself, while it is being imported
        raise AttributeError(name)
    from . import api

    if name == "__all__" or name in api.__all__:
        return getattr(api, name)
    if name in globals():  # a submodule that importing the API attached to the package
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    from . import api

    return sorted(set(globals()) | set(api.__all__))
