import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


def _sphere_scene(names, radius: float = 0.012, contact: str | None = "rolling_twist") -> str:
    head = f'contact = "{contact}"\n' if contact else ""
    return head + "".join(f'[[finger]]\nname = "{n}"\nsurface = {{ type = "sphere", radius = {radius} }}\n' for n in names)


@pytest.fixture
def sphere_scene():
    """The text of a scene file (``docs/formats.md``) with one sphere tip per finger: call it with the finger
    names (and optionally ``radius`` in m and the default ``contact`` type, None: no contact line); shared by
    the tests that write scene files."""
    return _sphere_scene
