"""Shared pytest setup."""

import os

# Headless test machines have no display: render MuJoCo scenes off-screen through EGL.
os.environ.setdefault("MUJOCO_GL", "egl")

import torch

# The tests' networks are tiny: one thread is faster than two and leaves the other core to a parallel job.
torch.set_num_threads(1)
