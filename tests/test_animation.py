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
