"""The one place that chooses MuJoCo's GL backend.

MuJoCo picks its backend when it is first imported and cannot change it afterwards, so entry
points (the CLI, sweep workers, benchmark scripts) call this before anything imports mujoco:
headless EGL unless the user chose a backend (e.g. MUJOCO_GL=osmesa). Library users who import
the simulator directly set MUJOCO_GL themselves; hybridnav.sim.render says so if it is missing.
"""

from __future__ import annotations

import os

DEFAULT_BACKEND = "egl"


def choose_gl_backend() -> str:
    """Set MUJOCO_GL to EGL unless it is set already; returns the backend in effect."""
    return os.environ.setdefault("MUJOCO_GL", DEFAULT_BACKEND)
