"""Camera, nested tag and detector: numbers from known poses over the platform."""

from __future__ import annotations

import math
import warnings

import cv2
import gymnasium as gym
import numpy as np
import pytest

import aerial_recovery_env  # noqa: F401
from aerial_recovery_env import SCENARIOS, AerialRecoveryEnv
from aerial_recovery_env.rotations import euler_to_rot
from aerial_recovery_env.vision import (
    INNER_ID,
    OUTER_ID,
    nested_tag_image,
    shared_detector,
    tag_assets,
)


def _place(env, height, offset=(0.0, 0.0), euler=(0.0, 0.0, 0.0)):
    """Child CoG ``height`` m above the platform centre (+ horizontal ``offset`` in W), with
    attitude ``euler`` relative to the platform's."""
    ms = env.truth().mother
    p = ms.platform_position + ms.rotation @ np.array([offset[0], offset[1], height])
    env.set_child_state(p, ms.velocity, ms.rotation @ euler_to_rot(*euler))
    truth_b = env.truth().rotation.T @ (ms.platform_position - env.truth().position)
    return truth_b


def test_texture_carries_both_tags_and_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("AERIAL_RECOVERY_CACHE", str(tmp_path))
    tex, mesh = tag_assets(2.0)
    assert tex.startswith(str(tmp_path)) and mesh.endswith(".obj")
    img = cv2.imread(tex, cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(img, nested_tag_image())
    # the process's shared detector: a pupil-apriltags Detector of its own would be freed by
    # its __del__, which aborts the process at random (see vision.shared_detector)
    found = {d.tag_id: d.hamming for d in shared_detector(1.0, 0.0).detect(img)}
    assert found == {OUTER_ID: 0, INNER_ID: 0}
    assert tag_assets(2.0) == (tex, mesh)  # second call reuses the files


POSES = [(h, off, e) for h in (1.0, 1.6, 2.55, 3.5)
         for off, e in (((0.0, 0.0), (0.0, 0.0, 0.0)),
                        ((0.3, -0.2), (0.15, -0.2, 0.6)),
                        ((-0.4, 0.3), (-0.25, 0.1, -1.2)))]


@pytest.mark.parametrize("scenario", ["hover", "circling"])
@pytest.mark.parametrize("height,offset,euler", POSES)
def test_detected_position_error_within_2pct_of_range_plus_2cm(make_env, scenario, height,
                                                               offset, euler):
    env = make_env(scenario=scenario)
    env.reset(seed=3)
    truth = _place(env, height, offset, euler)
    best = max(env.sensors["camera"].grab_frame()[1], key=lambda d: d.pixel_area)
    err = np.linalg.norm(best.position_b - truth)
    assert err <= 0.02 * np.linalg.norm(truth) + 0.02


def test_inner_tag_still_detected_where_outer_fills_the_view(make_env):
    env = make_env(scenario="hover")
    env.reset(seed=0)
    for height in (0.45, 0.6, 0.8):
        truth = _place(env, height, (0.02, -0.03))
        levels = {d.level: d for d in env.sensors["camera"].grab_frame()[1]}
        assert 1 not in levels, "the outer tag cannot fit the view this close"
        assert 2 in levels
        assert np.linalg.norm(levels[2].position_b - truth) <= 0.02 * np.linalg.norm(truth) + 0.02


def test_platform_outside_field_of_view_gives_no_detection(make_env):
    env = make_env(scenario="hover")
    env.reset(seed=0)
    for euler in ((math.radians(70), 0.0, 0.0), (0.0, math.radians(-75), 0.3)):
        _place(env, 2.5, (0.0, 0.0), euler)
        assert env.sensors["camera"].grab_frame()[1] == []
    # and a platform far to the side, level child
    _place(env, 2.5, (6.0, 0.0))
    assert env.sensors["camera"].grab_frame()[1] == []


def test_planar_renderer_matches_tinyrenderer(make_env):
    planar = make_env(scenario="circling", camera_noise=0.0, camera_exposure_time=0.0)
    tiny = make_env(scenario="circling", camera_noise=0.0, camera_exposure_time=0.0,
                    camera_renderer="tiny")
    for env in (planar, tiny):
        env.reset(seed=4)
    for height, off, e in POSES[::2]:
        images, dets = [], []
        for env in (planar, tiny):
            truth = _place(env, height, off, e)
            img, d = env.sensors["camera"].grab_frame()
            images.append(img.astype(int))
            dets.append({x.level: x.position_b for x in d})
        diff = np.abs(images[0] - images[1])
        assert diff.mean() < 8.0 and np.percentile(diff, 90) < 12
        assert dets[0].keys() == dets[1].keys() and dets[0]
        best = min(dets[0])  # the outer tag when both are seen
        assert np.linalg.norm(dets[0][best] - dets[1][best]) < 0.01 * np.linalg.norm(truth) + 0.02


def test_tag_fields_and_ageing_in_the_state_observation(make_env):
    env = make_env(scenario="hover-terminal", start_jitter=0.0)
    obs, _ = env.reset(seed=1)
    tag = env.layout.decode(obs)
    assert tag["tag_detected"][0] == 1.0 and tag["tag_level"][0] in (1.0, 2.0)
    assert tag["tag_age"][0] == 0.0
    truth = env.truth().rotation.T @ (env.truth().mother.platform_position - env.truth().position)
    assert np.linalg.norm(tag["tag_position"] - truth) < 0.1
    ages = []
    for _ in range(6):
        obs, *_ = env.step(env.hover_action)
        ages.append(round(float(env.layout.decode(obs)["tag_age"][0]), 6))
    # 30 Hz camera, 100 Hz control: frames are due at 0, 1/30, 2/30 s and taken at the first
    # control step at or after that (0, 0.04, 0.07 s); the fix ages in between
    assert ages == [0.01, 0.02, 0.03, 0.0, 0.01, 0.02]


def test_dropped_frames_give_no_fix(make_env):
    env = make_env(scenario="hover-terminal", camera_dropout=1.0)
    obs, _ = env.reset(seed=1)
    for _ in range(20):
        obs, *_ = env.step(env.hover_action)
    d = env.layout.decode(obs)
    assert d["tag_detected"][0] == 0.0 and d["tag_age"][0] == 10.0
    assert env.sensors["camera"].frames == 0


def test_camera_off_reports_no_tag(make_env):
    env = make_env(scenario="hover-terminal", camera=False)
    obs, _ = env.reset(seed=1)
    assert env.layout.decode(obs)["tag_level"][0] == 0.0
    with pytest.raises(ValueError, match="needs the camera"):
        AerialRecoveryEnv(scenario="hover", observation="vision", camera=False)


def test_vision_observation_is_a_dict_with_a_uint8_image(make_env):
    env = make_env(scenario="circling-terminal", observation="vision")
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"state", "image"}
    assert obs["image"].shape == (96, 96, 1) and obs["image"].dtype == np.uint8
    assert obs["image"].std() > 10  # the tag is in view: black and white cells
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
@pytest.mark.parametrize("action", ["ctbr", "motors"])
def test_check_env_passes_for_vision_observations(scenario, action):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("AerialRecovery-v0", scenario=scenario, observation="vision", action=action)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = AerialRecoveryEnv(scenario=scenario, observation="vision", action=action)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_env_checker.check_env(env, warn=True)
    env.close()


def test_vision_latency_delays_each_fix_exactly_and_keeps_its_exposure_stamp(make_env):
    """With 50 ms of processing a fix appears 5 control steps after its exposure, with the
    same content and an age of 50 ms then; the flight is the same (fixed actions)."""
    runs = {}
    for latency in (0.0, 0.05):
        env = make_env(scenario="hover-terminal", vision_latency=latency)
        obs, _ = env.reset(seed=3)
        decoded = [env.layout.decode(obs)]
        for _ in range(30):
            obs = env.step(env.hover_action)[0]
            decoded.append(env.layout.decode(obs))
        runs[latency] = decoded
    first = {lat: next(k for k, d in enumerate(r) if d["tag_level"][0] > 0)
             for lat, r in runs.items()}
    assert first[0.05] == first[0.0] + 5
    now, late = runs[0.0][first[0.0]], runs[0.05][first[0.05]]
    np.testing.assert_array_equal(late["tag_position"], now["tag_position"])
    assert late["tag_age"][0] == pytest.approx(now["tag_age"][0] + 0.05, abs=1e-6)
    # every later fix too: the delayed stream is the instant one shifted by 5 steps
    for k in range(first[0.0], 25):
        np.testing.assert_array_equal(runs[0.05][k + 5]["tag_position"],
                                      runs[0.0][k]["tag_position"])


def _window_cases(n: int = 120):
    """Frames from random poses over the platform (0.6-6 m, tilts to 0.3 rad), with the
    full-frame detector's best tag and the camera's platform window."""
    from aerial_recovery_env import AerialRecoveryEnv
    from aerial_recovery_env.rotations import euler_to_rot
    from aerial_recovery_env.vision import TagDetector

    env = AerialRecoveryEnv(scenario="circling")
    try:
        env.reset(seed=0)
        cam, ms = env.sensors["camera"], env.truth().mother
        rng = np.random.default_rng(0)
        for i in range(n):
            h, off, e = rng.uniform(0.6, 6.0), rng.uniform(-1.5, 1.5, 2), rng.uniform(-.3, .3, 3)
            p = ms.platform_position + ms.rotation @ np.array([off[0], off[1], h])
            env.set_child_state(p, ms.velocity, ms.rotation @ euler_to_rot(*e))
            gray, dets = cam.grab_frame(np.random.default_rng(i))
            yield cam, gray, TagDetector.best(dets), cam.platform_window()
    finally:
        env.close()


def test_search_window_finds_what_the_full_frame_finds():
    """The camera's search window (the platform's projected outline) at full size finds
    the full-frame detector's tag with the same pose (to 1 cm, typically 1e-6 m), and never
    one the full frame did not. At half size (used only for tags over 64 px wide) the
    corners move a little: measured median 3 mm, worst 2.8 cm over these poses."""
    from aerial_recovery_env.sensors.camera import DECIMATE_SIDE

    agree = total = 0
    coarse = []
    for cam, gray, full, win in _window_cases():
        found = cam.detector.detect(gray, win, 1.0, best_only=True) if win else []
        if full is None:
            assert not found
            continue
        total += 1
        if found and found[0].level == full.level:
            agree += 1
            assert np.linalg.norm(found[0].position_b - full.position_b) < 0.01
        if math.sqrt(full.pixel_area) > DECIMATE_SIDE:
            half = cam.detector.detect(gray, win, 2.0, best_only=True)
            if half and half[0].level == full.level:
                coarse.append(np.linalg.norm(half[0].position_b - full.position_b))
    assert total > 60 and agree >= 0.97 * total
    assert coarse and np.median(coarse) < 0.005 and max(coarse) < 0.05


def test_search_window_is_none_only_out_of_view_and_never_a_sliver():
    from aerial_recovery_env.sensors.camera import ROI_MIN

    for _, _, full, win in _window_cases(60):
        if win is None:
            assert full is None
        else:
            assert win[2] - win[0] >= ROI_MIN and win[3] - win[1] >= ROI_MIN
