"""``render_mode="human"`` (issue 18): PyBullet's GUI window whose camera follows the child,
in real time; a clear error where there is no display; ``render_fps`` at the step rate."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest

import aerial_recovery_env  # noqa: F401
from aerial_recovery_env import chase, sim
from aerial_recovery_env.rotations import euler_to_rot

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="DISPLAY is X11's")
def test_human_mode_without_a_display_names_the_alternatives(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="needs a display.*xvfb-run.*rgb_array"):
        gym.make("AerialRecovery-v0", render_mode="human")
    with pytest.raises(ValueError, match="unknown render_mode 'window'"):
        gym.make("AerialRecovery-v0", render_mode="window")


@pytest.mark.parametrize("control_hz", [100, 50])
def test_render_fps_is_the_step_rate(control_hz):
    """One frame per step: a video written at render_fps plays at the simulation's pace."""
    env = gym.make("AerialRecovery-v0", render_mode="rgb_array", camera=False,
                   control_hz=control_hz)
    assert env.metadata["render_fps"] == control_hz
    env.reset(seed=0)
    assert env.render().shape == (360, 480, 3)
    env.close()


def test_gui_camera_is_the_chase_camera():
    """The GUI's camera (distance, yaw, pitch about the child) is the rgb_array chase view."""
    cid = pb.connect(pb.DIRECT)
    try:
        for yaw in (0.0, 0.7, 2.5, -1.9):
            p = np.array([3.0, -2.0, 5.0])
            r = euler_to_rot(0.1, -0.2, yaw)
            eye = chase.chase_eye(p, r)
            want = pb.computeViewMatrix(eye.tolist(), p.tolist(), [0, 0, 1],
                                        physicsClientId=cid)
            dist, y, pitch = chase.chase_angles(r)
            got = pb.computeViewMatrixFromYawPitchRoll(p.tolist(), dist, y, pitch, 0, 2,
                                                       physicsClientId=cid)
            np.testing.assert_allclose(got, want, atol=1e-5)
    finally:
        pb.disconnect(cid)


def test_human_mode_steps_in_real_time_headless(monkeypatch):
    """The human-mode code path with the window replaced by a DIRECT client: the camera
    is pointed every step and the episode is held to real time."""
    monkeypatch.setattr(sim, "_connect_gui", lambda: pb.connect(pb.DIRECT))
    shown = []
    monkeypatch.setattr(sim.BulletWorld, "show", lambda self, p, r: shown.append(p.copy()))
    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", render_mode="human",
                   camera=False)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(30):
        env.step(np.zeros(4))
    assert time.perf_counter() - t0 >= 0.29  # 30 steps of 10 ms, not faster
    assert len(shown) == 31 and env.render() is None
    env.close()


def test_the_window_under_xvfb(tmp_path):
    """Under Xvfb (Debian's ``xvfb`` package) the GUI window opens and shows the scene: the
    tag's black and white, the ground, the sky."""
    if shutil.which("xvfb-run") is None:
        pytest.skip("Xvfb is not installed here (Debian: apt install xvfb), so PyBullet's "
                    "window was not opened; the headless tests above cover the code path")
    out = tmp_path / "viewer.png"
    run = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1280x900x24", sys.executable,
                          str(ROOT / "tests" / "viewer_shot.py"), str(out)],
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert run.returncode == 0 and out.is_file(), run.stdout[-2000:] + run.stderr[-2000:]
    from PIL import Image

    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    black = np.all(img < 40, axis=2).mean()
    white = np.all(img > 220, axis=2).mean()
    green = ((img[..., 1] > img[..., 0] + 15) & (img[..., 1] > img[..., 2] + 15)).mean()
    assert black > 0.002 and white > 0.002 and green > 0.2, (black, white, green)
