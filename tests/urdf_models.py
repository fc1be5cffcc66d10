"""Small URDF models built in the tests (shared by the hand-kinematics tests; not a test module)."""

INERTIAL = '<inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>'
LIMIT = '<limit lower="-2" upper="2" effort="1" velocity="1"/>'


def joint(name, kind, parent, child, origin, axis, extra=""):
    lim = "" if kind == "continuous" else LIMIT
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin {origin}/><axis xyz="{axis}"/>{lim}{extra}</joint>')


def link(name, collision=""):
    return f'<link name="{name}">{INERTIAL}{collision}</link>'


def two_fingers(mimic_axis: str = "0 1 0") -> str:
    """Two fingers with tips ``l3`` and ``m2``: a revolute, a continuous and a mimic-coupled joint (its axis
    ``mimic_axis``, in the parent frame); a prismatic and a revolute joint."""
    return "".join([
        '<robot name="t">',
        link("base"), link("l1"), link("l2"), link("m1"),
        link("l3", '<collision><origin xyz="0.001 0.002 0.03" rpy="0.1 0.2 0.3"/><geometry><sphere radius="0.01"/></geometry></collision>'),
        link("m2", '<collision><origin xyz="0 0 0.02"/><geometry><sphere radius="0.008"/></geometry></collision>'),
        joint("j1", "revolute", "base", "l1", 'xyz="0 0.02 0.01" rpy="0.3 0 0.1"', "0 0 1"),
        joint("j2", "continuous", "l1", "l2", 'xyz="0 0 0.04"', "0 1 0"),
        joint("j3", "revolute", "l2", "l3", 'xyz="0 0 0.03"', mimic_axis, '<mimic joint="j2" multiplier="0.7" offset="0.1"/>'),
        joint("k1", "prismatic", "base", "m1", 'xyz="0 -0.02 0.01"', "1 0 0"),
        joint("k2", "revolute", "m1", "m2", 'xyz="0 0 0.03"', "1 0 0"),
        "</robot>",
    ])
