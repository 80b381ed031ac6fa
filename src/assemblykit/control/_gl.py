"""Offscreen GL for MuJoCo on headless machines.

Called only in the process that renders (see :func:`assemblykit.control._figures.render_peg_gif`):
loading an EGL stack (Mesa's llvmpipe brings its own LLVM) into the process that later
loads torch's triton (another LLVM) crashes it, so the trial process never loads GL.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any


def ensure_offscreen_gl() -> None:
    """Use EGL for MuJoCo's offscreen rendering when there is no display (headless runs).

    Must run before ``mujoco`` is first imported (it reads ``MUJOCO_GL`` then); it does not
    override a ``MUJOCO_GL`` that is already set.
    """
    if not os.environ.get("DISPLAY") and "MUJOCO_GL" not in os.environ:
        os.environ["MUJOCO_GL"] = "egl"
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


@contextlib.contextmanager
def offscreen_env() -> Iterator[None]:
    """Set ``MUJOCO_GL=egl`` (headless) only while child processes are spawned.

    A spawned renderer inherits the environment at start; it must see the variable before
    anything in it imports mujoco (unpickling its task imports ``assemblykit.control``,
    which imports scene modules). This process keeps its own GL choice: the variables are
    restored on exit.
    """
    keys = ("MUJOCO_GL", "PYOPENGL_PLATFORM")
    saved = {k: os.environ.get(k) for k in keys}
    ensure_offscreen_gl()
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


_SCENES: dict[str, Any] = {}


def worker_scene(scene_cls: Any, config_cls: Any, cfg_dict: dict[str, Any]) -> Any:
    """One compiled scene per worker process (its GL contexts are reused across trials);
    a trial with another config closes the old scene first."""
    import json

    key = json.dumps([scene_cls.__name__, cfg_dict], sort_keys=True)
    if key not in _SCENES:
        for s in _SCENES.values():
            s.close()
        _SCENES.clear()
        _SCENES[key] = scene_cls(config_cls.from_dict(cfg_dict))
    return _SCENES[key]
