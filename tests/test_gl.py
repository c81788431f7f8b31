"""GL backend selection: chosen before mujoco is imported, and a clear error when no backend works."""

import os

import mujoco
import pytest

from rclip_policy import gl
from rclip_policy.envs.render import SceneRenderer


def test_backend_is_set_in_code():
    assert os.environ["MUJOCO_GL"] in ("egl", "osmesa")
    assert gl.check_gl() == os.environ["MUJOCO_GL"]


def test_missing_backend_says_what_to_install(monkeypatch):
    def broken(*args, **kwargs):
        raise mujoco.FatalError("an OpenGL platform library has not been loaded into this process")

    monkeypatch.setattr(mujoco, "Renderer", broken)
    with pytest.raises(gl.GLBackendError, match="apt-get install libegl1"):
        gl.check_gl()
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
    with pytest.raises(gl.GLBackendError, match="MUJOCO_GL=osmesa"):
        SceneRenderer(model, 8, 8, "overview")
