"""Hands: joint angles to fingertip poses and twists.

:mod:`~kincontact.hands.base` (the :class:`~kincontact.hands.base.Hand` interface the core uses),
:mod:`~kincontact.hands.chain` (serial-chain hands, the built-in DLR-Hand-II-like hand, URDF/MJCF export),
:mod:`~kincontact.hands.adapters` (URDF/MJCF through Pinocchio or MuJoCo), :mod:`~kincontact.hands.models`
(hands by name or from a model file and a tips file; ``data/``: the tips files of the known hands).
Importing this package imports no backend.
"""
