"""Simulated outdoor world (MuJoCo).

MuJoCo picks its GL backend when it is first imported, so headless EGL is chosen here, before
any sim module imports mujoco; set MUJOCO_GL yourself (e.g. osmesa) to override.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
