"""A hand whose base moves (a floating root, a hand on an arm): the contacts do not depend on the base's
motion, which is why joint logs carry no base pose and a floating root is held at its file pose
(docs/formats.md, "Floating roots")."""

import numpy as np
import pytest

from kincontact.identify import IdentifyOptions, identify
from kincontact.logs import FingertipLog
from kincontact.rotations import exp_so3
from kincontact.scene import Scene
from kincontact.surfaces import Capsule, Ellipsoid, Sphere
from kincontact.synthetic import synthetic_log


def _move_base(log: FingertipLog, rng) -> FingertipLog:
    """The log as seen from a world in which the hand's base moves: pose ``(R_b(t), p_b(t))``, base twist
    ``(v_b, ω_b)`` (the velocity of the base origin, world axes); tip twists stay LOCAL_WORLD_ALIGNED."""
    t = log.t
    a, f = rng.normal(size=3), rng.uniform(0.5, 1.5, size=3)
    phi = a[None] * np.sin(f[None] * t[:, None])  # a rotation vector that varies along a fixed axis per component
    R_b = exp_so3(phi)
    h = 1e-6
    dR = (exp_so3(a[None] * np.sin(f[None] * (t[:, None] + h))) - exp_so3(a[None] * np.sin(f[None] * (t[:, None] - h)))) / (2 * h)
    W = dR @ np.swapaxes(R_b, -1, -2)
    w_b = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=-1)
    c, g = rng.normal(size=3) * 0.2, rng.uniform(0.3, 1.0, size=3)
    p_b = c[None] * np.cos(g[None] * t[:, None])
    v_b = -c[None] * g[None] * np.sin(g[None] * t[:, None])
    pos = np.einsum("mij,mfj->mfi", R_b, log.tip_pos) + p_b[:, None]
    rot = np.einsum("mij,mfjk->mfik", R_b, log.tip_rot)
    ang = np.einsum("mij,mfj->mfi", R_b, log.tip_ang_vel) + w_b[:, None]
    lin = np.einsum("mij,mfj->mfi", R_b, log.tip_lin_vel) + v_b[:, None] + np.cross(w_b[:, None], pos - p_b[:, None])
    return FingertipLog(t, pos, rot, lin, ang, log.finger_names)


@pytest.mark.parametrize("contact", ["rolling_twist", "rolling"])
def test_contacts_do_not_depend_on_the_base_motion(contact):
    sc = Scene(("a", "b", "c"), (Sphere(0.012), Ellipsoid([0.008, 0.010, 0.014]), Capsule(0.012, 0.010)), contact)
    log, _ = synthetic_log(sc, m=30, rng=5, noise=0.01)
    log = FingertipLog(log.t, log.tip_pos, log.tip_rot, log.tip_lin_vel, log.tip_ang_vel, log.finger_names)
    moved = _move_base(log, np.random.default_rng(1))
    assert np.abs(moved.tip_ang_vel - log.tip_ang_vel).max() > 0.1  # the base really moves the tips
    opts = IdentifyOptions(step_tol=1e-14, cost_tol=0.0, grad_tol=0.0)
    base, res = identify(log, sc, options=opts), identify(moved, sc, options=opts)
    np.testing.assert_allclose(res.contact_point_tip, base.contact_point_tip, atol=1e-8 * sc.L)
    np.testing.assert_allclose(res.cost, base.cost, rtol=1e-7)
