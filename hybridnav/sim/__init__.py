"""Simulated outdoor world (MuJoCo).

MuJoCo picks its GL backend when it is first imported; entry points choose headless EGL through
hybridnav.gl. Importing the simulator from your own script on a machine without a display, set
MUJOCO_GL (e.g. egl or osmesa) first.
"""
