"""Choose MuJoCo's OpenGL backend *before* mujoco is imported.

MuJoCo reads ``MUJOCO_GL`` once, at import time, so every module that imports mujoco imports this
module first. The order of preference is EGL (Mesa llvmpipe or a GPU driver) then OSMesa; a user's
own ``MUJOCO_GL`` is respected. :func:`check_gl` makes a 1x1 offscreen context and turns the
cryptic failures of a missing backend into one error that says what to install.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import importlib.util
import os
import sys



def _probe_backend() -> str:
    """EGL when its library loads, else OSMesa when that loads, else EGL (check_gl explains the failure)."""
    for name, lib in (("egl", "EGL"), ("osmesa", "OSMesa")):
        path = ctypes.util.find_library(lib)
        if path is None:
            continue
        try:
            ctypes.CDLL(path)
        except OSError:
            continue
        return name
    return "egl"


def _preload_triton() -> None:
    """Load triton's native library before Mesa's.

    triton (which torch._dynamo imports lazily, e.g. when open_clip builds a model) bundles its own LLVM; loading
    it *after* Mesa llvmpipe has created a GL context segfaults the process. Loading it first is safe.
    """
    if importlib.util.find_spec("triton") is not None:
        try:
            import triton  # noqa: F401, PLC0415
        except ImportError:  # a broken triton install only matters to GPU users; rendering works without it
            pass


_preload_triton()

if "mujoco" not in sys.modules and "MUJOCO_GL" not in os.environ:
    os.environ["MUJOCO_GL"] = _probe_backend()
if "mujoco" not in sys.modules:
    if os.environ["MUJOCO_GL"] == "osmesa":
        # PyOpenGL needs its platform set to match, or it tries GLX.
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    elif os.environ["MUJOCO_GL"] == "egl":
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


class GLBackendError(RuntimeError):
    """No usable offscreen OpenGL backend for MuJoCo rendering."""


INSTALL_HINT = (
    "Offscreen rendering needs EGL or OSMesa. On Debian/Ubuntu install one of:\n"
    "  apt-get install libegl1 libgl1 libglvnd0 libgles2 libegl-mesa0   (EGL, Mesa llvmpipe or a GPU driver)\n"
    "  apt-get install libosmesa6                                     (OSMesa, slower)\n"
    "then choose it with MUJOCO_GL=egl or MUJOCO_GL=osmesa (set before Python starts)."
)


def backend() -> str:
    """The backend MuJoCo will use (or uses) in this process."""
    return os.environ.get("MUJOCO_GL", "egl")


def check_gl() -> str:
    """Create and free a tiny offscreen context; return the backend name or raise GLBackendError."""
    name = backend()
    try:
        # Imported after the environment variable is set; an invalid MUJOCO_GL already fails at this import.
        import mujoco  # noqa: PLC0415

        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
        renderer = mujoco.Renderer(model, 8, 8)
        renderer.close()
    except Exception as err:  # mujoco raises assorted errors (RuntimeError, AttributeError, ImportError)
        raise GLBackendError(f"MUJOCO_GL={name!r} cannot create an offscreen context ({err}).\n{INSTALL_HINT}") from err
    return name
