"""Animation export: ``record_episode(...).save("x.gif")`` writes a valid GIF with one frame per
drawn step; ``.mp4`` needs ffmpeg and says so."""

import shutil

import numpy as np
import pytest

pytest.importorskip("matplotlib")
Image = pytest.importorskip("PIL.Image")

import fftenv
from fftenv import rendering


def _zero(obs, infos):
    return {a: np.zeros(2) for a in obs}


def _episode(steps=6):
    env = fftenv.parallel_env(scenario="paper", max_cycles=steps, control_dt=0.05)
    return fftenv.record_episode(env, _zero, seed=0)


def test_episode_saves_a_gif_with_the_right_frame_count(tmp_path):
    ep = _episode(6)  # 7 rows: the reset and 6 steps
    assert isinstance(ep, fftenv.Episode) and isinstance(ep, dict) and ep.config.n_robots == 4
    p = ep.save(str(tmp_path / "x.gif"), every=2, size=(3, 3), dpi=60)  # rows 0, 2, 4, 6
    with Image.open(p) as im:
        assert im.format == "GIF" and im.n_frames == 4 and im.size == (180, 180)
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB")))
    assert not np.array_equal(frames[0], frames[-1])  # the robots move
    assert len(np.unique(frames[-1].reshape(-1, 3), axis=0)) > 10  # a picture, not a blank canvas


def test_last_state_always_drawn_and_default_speed(tmp_path):
    ep = _episode(5)  # 6 rows
    assert len(ep.frames(every=2, size=(2, 2), dpi=40)) == 4  # rows 0, 2, 4 and the last, 5
    # fps 10 at 0.05 s per step and real time: every 2nd step
    p = ep.save(str(tmp_path / "y.gif"), fps=10, size=(2, 2), dpi=40)
    with Image.open(p) as im:
        assert im.n_frames == 4 and im.info["duration"] == 100


def test_mp4_needs_ffmpeg_and_unknown_formats_fail(tmp_path, monkeypatch):
    frames = [np.zeros((8, 8, 3), np.uint8)] * 2
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(RuntimeError, match="needs ffmpeg"):
        rendering.save_animation(frames, str(tmp_path / "x.mp4"))
    with pytest.raises(ValueError, match="use .gif or .mp4"):
        rendering.save_animation(frames, str(tmp_path / "x.avi"))
    with pytest.raises(ValueError, match="no frames"):
        rendering.save_animation([], str(tmp_path / "x.gif"))


def test_frames_of_the_gymnasium_view_save_as_a_gif(tmp_path):
    import gymnasium as gym

    genv = gym.make("fftenv/PathFormation-v1", max_cycles=5, render_mode="rgb_array")
    genv.reset(seed=0)
    frames = [genv.render()]
    for _ in range(2):
        genv.step(genv.action_space.sample())
        frames.append(genv.render())
    genv.close()
    p = fftenv.save_animation(frames, str(tmp_path / "g.gif"), fps=5)
    with Image.open(p) as im:
        assert im.n_frames == 3 and im.size == frames[0].shape[1::-1] and im.info["duration"] == 200


def test_gymnasium_record_video_drives_the_env(tmp_path, monkeypatch):
    """RecordVideo (which writes through moviepy, not installed here: a stand-in receives what
    it would encode) records one rgb frame per reset and step at the env's render_fps."""
    import sys
    import types

    import gymnasium as gym
    from gymnasium.wrappers import RecordVideo

    got = {}

    class Clip:
        def __init__(self, frames, fps):
            got["frames"], got["fps"] = list(frames), fps

        def write_videofile(self, path, logger=None):
            got["path"] = path

    fake = types.ModuleType("moviepy")
    clip_mod = types.ModuleType("moviepy.video.io.ImageSequenceClip")
    clip_mod.ImageSequenceClip = Clip
    for name, mod in (("moviepy", fake), ("moviepy.video", types.ModuleType("moviepy.video")),
                      ("moviepy.video.io", types.ModuleType("moviepy.video.io")),
                      ("moviepy.video.io.ImageSequenceClip", clip_mod)):
        monkeypatch.setitem(sys.modules, name, mod)
    env = RecordVideo(gym.make("fftenv/PathFormation-v1", max_cycles=4, render_mode="rgb_array"), str(tmp_path / "v"),
                      episode_trigger=lambda k: True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        done = term or trunc
    env.close()
    assert len(got["frames"]) == 5 and got["fps"] == 25 and got["path"].endswith(".mp4")
    assert got["frames"][0].shape == (480, 480, 3) and got["frames"][0].dtype == np.uint8
