# MuJoCo's bindings are compiled modules without type stubs, so a type checker sees none of their names
# (mujoco.MjData, mujoco.mj_kinematics, ...); this stub makes every attribute of `mujoco` Any instead.
from typing import Any

def __getattr__(name: str) -> Any: ...
