"""Error classes of kincontact: one root class, one subclass per kind of failure."""

from __future__ import annotations


class KinContactError(Exception):
    """Root of every error raised on purpose by kincontact."""


class InputError(KinContactError, ValueError):
    """An argument, array, file or scene entry is malformed (shape, finiteness, range, name)."""


class ModelError(KinContactError):
    """A hand model cannot be built (unknown frame, file that does not parse, missing backend)."""


class MissingDependencyError(KinContactError, ImportError):
    """An optional dependency (an extra) is needed but not installed."""


class IdentificationError(KinContactError):
    """The identification or observer could not produce an answer from the given data."""
