"""A scene: which fingers touch, with which fingertip surface and which contact type.

Lengths in metres; see ``docs/conventions.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import finger_indices, positive
from .contact import ContactType
from .errors import InputError
from .surfaces import Surface

__all__ = ["Scene"]


@dataclass(frozen=True)
class Scene:
    """Fingers in contact: names, tip surfaces (tip coordinates) and per-finger contact types.

    ``length_scale`` is the characteristic length ``L`` (m) that weighs linear against angular velocity;
    ``None`` means the mean size of the fingertip surfaces.
    """

    finger_names: tuple[str, ...]
    surfaces: tuple[Surface, ...]
    contact_types: tuple[ContactType, ...]
    length_scale: float | None = None

    def __post_init__(self):
        for what in ("finger_names", "surfaces"):
            if isinstance(getattr(self, what), (str, bytes)) or not hasattr(getattr(self, what), "__iter__"):
                raise InputError(f"scene {what}: expected a sequence, got {type(getattr(self, what)).__name__}")
        if not isinstance(self.contact_types, (str, ContactType)) and not hasattr(self.contact_types, "__iter__"):
            raise InputError(f"scene contact_types: expected a contact type or a sequence of them, got {self.contact_types!r}")
        names = tuple(str(x) for x in self.finger_names)
        n = len(names)
        if n < 2:
            raise InputError(f"scene: at least 2 fingers are needed, got {n}")
        if len(set(names)) != n:
            raise InputError(f"scene: finger names must be unique, got {list(names)}")
        surfaces = tuple(self.surfaces)
        if len(surfaces) != n or not all(isinstance(s, Surface) for s in surfaces):
            raise InputError(f"scene: expected {n} Surface objects, got {len(surfaces)}")
        ct = self.contact_types
        if isinstance(ct, (str, ContactType)):
            ct = (ct,) * n
        ct = tuple(ct)
        if len(ct) != n:
            raise InputError(f"scene: expected {n} contact types, got {len(ct)}")
        ct = tuple(ContactType.parse(c, f"scene finger {names[i]!r}") for i, c in enumerate(ct))
        object.__setattr__(self, "finger_names", names)
        object.__setattr__(self, "surfaces", surfaces)
        object.__setattr__(self, "contact_types", ct)
        if self.length_scale is not None:
            object.__setattr__(self, "length_scale", positive(self.length_scale, "scene length_scale"))

    @classmethod
    def uniform(cls, surfaces, contact: ContactType | str = ContactType.ROLLING_TWIST, names=None, length_scale=None) -> "Scene":
        """A scene whose fingers all share one contact type; names default to ``finger0, finger1, ...``."""
        if isinstance(surfaces, Surface) or not hasattr(surfaces, "__iter__"):
            raise InputError(f"Scene.uniform: expected a sequence of Surface objects, got {type(surfaces).__name__}")
        surfaces = tuple(surfaces)
        names = tuple(names) if names is not None else tuple(f"finger{i}" for i in range(len(surfaces)))
        return cls(names, surfaces, (ContactType.parse(contact),) * len(surfaces), length_scale)

    @property
    def n(self) -> int:
        """Number of fingers."""
        return len(self.finger_names)

    @property
    def L(self) -> float:
        """The characteristic length in metres (``length_scale`` or the mean tip size)."""
        if self.length_scale is not None:
            return self.length_scale
        return float(np.mean([s.size for s in self.surfaces]))

    def select(self, fingers) -> "Scene":
        """The scene restricted to some fingers (indices or names), in the given order."""
        idx = finger_indices(fingers, self.finger_names)
        return Scene(
            tuple(self.finger_names[i] for i in idx),
            tuple(self.surfaces[i] for i in idx),
            tuple(self.contact_types[i] for i in idx),
            self.length_scale,
        )

    def scaled(self, factor: float) -> "Scene":
        """The same scene with every length multiplied by ``factor``."""
        factor = positive(factor, "scaled factor")
        return Scene(
            self.finger_names,
            tuple(s.scaled(factor) for s in self.surfaces),
            self.contact_types,
            None if self.length_scale is None else self.length_scale * factor,
        )
