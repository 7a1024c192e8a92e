"""The env's rgb_array top view, and gymnasium.make(..., max_episode_steps=K) as the env's cap."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import soarbench
from soarbench.env import SoaringEnv

SIZE = 480
AXES = (0.1, 0.08, 0.85, 0.85)  # the top view's axes rectangle (figure fractions), square
STRAIGHT, TURN_RIGHT = 4, 7


def to_pixel(xy_m: np.ndarray, box_m: float = 300.0) -> np.ndarray:
    """Box coordinates -> (column, row) pixels of the frame, worked out by hand from the layout."""
    left, bottom, w, h = AXES
    col = (left + w * xy_m[..., 0] / box_m) * SIZE
    row = SIZE - (bottom + h * xy_m[..., 1] / box_m) * SIZE
    return np.stack([col, row], axis=-1)


def distance_to_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def test_frame_is_an_rgb_array_and_only_rgb_array_is_offered():
    env = SoaringEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (SIZE, SIZE, 3) and frame.dtype == np.uint8
    assert SoaringEnv().render() is None  # no render mode: nothing drawn
    with pytest.raises(ValueError, match="rgb_array"):
        SoaringEnv(render_mode="human")
    check_env(SoaringEnv(render_mode="rgb_array"), skip_render_check=False)


def test_the_track_is_drawn_where_the_glider_flew():
    env = SoaringEnv(render_mode="rgb_array")
    env.reset(seed=0, options={"episode": 3})
    start_xy = env.state[:2].copy()
    before = env.render().astype(int)
    for _ in range(30):
        env.step(STRAIGHT)
    now_xy = env.state[:2].copy()
    after = env.render().astype(int)
    changed = np.abs(after - before).sum(axis=2) > 60
    title_rows = int(SIZE * (1 - AXES[1] - AXES[3]))  # the title (step, altitude) changes too
    changed[:title_rows] = False
    rows, cols = np.nonzero(changed)
    px = np.stack([cols + 0.5, rows + 0.5], axis=1)
    a, b = to_pixel(start_xy), to_pixel(now_xy)
    assert np.linalg.norm(b - a) > 30  # it moved far enough to tell
    d = distance_to_segment(px, a, b)
    assert len(d) > 50
    assert np.mean(d < 8.0) > 0.95  # what changed is the new track and the moved glider
    near_new = np.linalg.norm(px - b, axis=1) < 6.0
    assert near_new.sum() > 10  # the glider marker is drawn at its new place


def test_a_turning_track_bends_right_in_the_picture():
    env = SoaringEnv(render_mode="rgb_array")
    env.reset(seed=1, options={"episode": 1})
    blank = env.render().astype(int)
    xy = [env.state[:2].copy()]
    for _ in range(12):
        env.step(TURN_RIGHT)
        xy.append(env.state[:2].copy())
    changed = np.abs(env.render().astype(int) - blank).sum(axis=2) > 60
    changed[: int(SIZE * (1 - AXES[1] - AXES[3]))] = False
    rows, cols = np.nonzero(changed)
    px = np.stack([cols + 0.5, rows + 0.5], axis=1)
    path = to_pixel(np.array(xy))
    d = np.min([distance_to_segment(px, path[i], path[i + 1]) for i in range(len(path) - 1)],
               axis=0)
    assert np.mean(d < 8.0) > 0.95


def test_render_collection_and_record_video_take_the_frames(tmp_path):
    env = gym.make(soarbench.ENV_ID, render_mode="rgb_array_list", max_episode_steps=5)
    env.reset(seed=2)
    for _ in range(5):
        env.step(STRAIGHT)
    frames = env.render()
    assert len(frames) == 6 and all(f.shape == (SIZE, SIZE, 3) for f in frames)
    pytest.importorskip("moviepy", reason="RecordVideo writes files with moviepy (not installed)")
    from gymnasium.wrappers import RecordVideo

    videos = tmp_path / "videos"
    env = RecordVideo(gym.make(soarbench.ENV_ID, render_mode="rgb_array", max_episode_steps=5),
                      str(videos), episode_trigger=lambda k: True)
    env.reset(seed=2)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(STRAIGHT)
        done = term or trunc
    env.close()
    assert list(videos.glob("*.mp4"))


@pytest.mark.parametrize("cap", [1, 7, 40])
def test_make_with_max_episode_steps_sets_the_env_cap(cap):
    made = gym.make(soarbench.ENV_ID, max_episode_steps=cap)
    assert made.unwrapped.max_steps == cap
    own = SoaringEnv(max_steps=cap)  # the oracle: the env's own cap, set by its constructor
    for env in (made, own):
        env.reset(seed=5, options={"episode": 2})
    steps = 0
    while True:
        a = made.step(TURN_RIGHT)
        b = own.step(TURN_RIGHT)
        steps += 1
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
        assert a[4]["termination"] == b[4]["termination"]
        if a[2] or a[3]:
            break
    assert steps == cap and a[3] and not a[2]
    assert a[4]["termination"] == "timeout"


def test_max_episode_steps_above_the_default_cap_raises_it_and_conflicts_are_refused():
    assert gym.make(soarbench.ENV_ID, max_episode_steps=900).unwrapped.max_steps == 900
    assert gym.make(soarbench.ENV_ID).unwrapped.max_steps == 500  # no TimeLimit: env default
    assert gym.make(soarbench.ENV_ID, max_steps=30).unwrapped.max_steps == 30
    assert gym.make(soarbench.ENV_ID, max_steps=30,
                    max_episode_steps=30).unwrapped.max_steps == 30
    with pytest.raises(ValueError, match="disagree"):
        gym.make(soarbench.ENV_ID, max_steps=30, max_episode_steps=40)
    remade = gym.make(gym.make(soarbench.ENV_ID, max_episode_steps=12).spec)
    assert remade.unwrapped.max_steps == 12
