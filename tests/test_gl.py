"""GL backend selection: the package chooses it before mujoco is imported, respects a user's choice, and a
backend that cannot work gives one error that says what to install.

The choice happens once per process (mujoco reads ``MUJOCO_GL`` when it is imported), so those tests run a fresh
interpreter with a controlled environment instead of this test process, whose backend is already fixed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from rclip_policy import gl  # before mujoco: the package chooses the backend (conftest does not)

import mujoco  # noqa: E402

from rclip_policy.envs.render import SceneRenderer  # noqa: E402

# Prints what the fresh process chose, and which GL context class mujoco loaded for it.
PROBE = """
import json, os
from rclip_policy import gl
chosen = os.environ.get("MUJOCO_GL")
import mujoco
print(json.dumps({"chosen": chosen, "context": mujoco.GLContext.__module__, "probe": gl._probe_backend(),
                  "pyopengl": os.environ.get("PYOPENGL_PLATFORM"), "checked": gl.check_gl()}))
"""


def _python(code: str, **env: str | None) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter; ``env`` entries override (None: remove) this process's variables."""
    full = dict(os.environ)
    for key, value in env.items():
        if value is None:
            full.pop(key, None)
        else:
            full[key] = value
    return subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True, timeout=120)


def test_package_chooses_the_backend_before_mujoco() -> None:
    res = _python(PROBE, MUJOCO_GL=None, PYOPENGL_PLATFORM=None)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    # Without MUJOCO_GL mujoco itself would load GLFW (needs a display); the package picks an offscreen one.
    assert out["chosen"] == out["probe"] and out["chosen"] in ("egl", "osmesa")
    assert out["context"] == f"mujoco.{out['chosen']}"
    assert out["pyopengl"] == out["chosen"] and out["checked"] == out["chosen"]


def test_users_backend_is_respected() -> None:
    code = "import os; from rclip_policy import gl; print(os.environ['MUJOCO_GL'], os.environ['PYOPENGL_PLATFORM'], gl.backend())"
    res = _python(code, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM=None)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["osmesa", "osmesa", "osmesa"]


def test_bogus_backend_says_what_to_install() -> None:
    code = ("from rclip_policy import gl\n"
            "try:\n    gl.check_gl()\nexcept gl.GLBackendError as e:\n    print('GLBackendError:', e)\n")
    res = _python(code, MUJOCO_GL="bogus")
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("GLBackendError: MUJOCO_GL='bogus'")
    assert "apt-get install libegl1" in res.stdout and "MUJOCO_GL=egl or MUJOCO_GL=osmesa" in res.stdout


def test_this_process_renders_with_the_chosen_backend() -> None:
    assert gl.check_gl() == gl.backend() == os.environ["MUJOCO_GL"]


def test_missing_backend_says_what_to_install(monkeypatch) -> None:
    def broken(*args, **kwargs):
        raise mujoco.FatalError("an OpenGL platform library has not been loaded into this process")

    monkeypatch.setattr(mujoco, "Renderer", broken)
    with pytest.raises(gl.GLBackendError, match="apt-get install libegl1"):
        gl.check_gl()
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
    with pytest.raises(gl.GLBackendError, match="MUJOCO_GL=osmesa"):
        SceneRenderer(model, 8, 8, "overview")
