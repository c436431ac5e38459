"""Shared pytest setup."""

import os

# Headless test machines have no display: render MuJoCo scenes off-screen through EGL.
os.environ.setdefault("MUJOCO_GL", "egl")
