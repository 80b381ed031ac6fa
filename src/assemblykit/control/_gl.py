"""Offscreen GL for MuJoCo on headless machines.

Called only in the process that renders (see :func:`assemblykit.control._figures.render_peg_gif`):
loading an EGL stack (Mesa's llvmpipe brings its own LLVM) into the process that later
loads torch's triton (another LLVM) crashes it, so the trial process never loads GL.
"""

from __future__ import annotations

import os


def ensure_offscreen_gl() -> None:
    """Use EGL for MuJoCo's offscreen rendering when there is no display (headless runs).

    Must run before ``mujoco`` is first imported (it reads ``MUJOCO_GL`` then); it does not
    override a ``MUJOCO_GL`` that is already set.
    """
    if not os.environ.get("DISPLAY") and "MUJOCO_GL" not in os.environ:
        os.environ["MUJOCO_GL"] = "egl"
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
