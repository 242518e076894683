"""Rendering: frames, GIF streaming over thousands of frames with flat memory, no
overwriting, and a clear error for a missing extra."""

import os

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.baselines.policies import RandomPolicy
from undulating_marl.envs.rendering import Renderer, VideoWriter, save_video

Image = pytest.importorskip("PIL.Image")


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def test_rgb_array_frames_change_and_follow_the_robots():
    env = um.parallel_env(render_mode="rgb_array", max_cycles=50)
    obs, _ = env.reset(seed=0)
    f0 = env.render()
    assert f0.shape == (512, 512, 3) and f0.dtype == np.uint8
    for _ in range(5):
        obs, *_ = env.step({a: np.ones(2, np.float32) for a in env.agents})
    f1 = env.render()
    assert (f0 != f1).any(axis=-1).mean() > 0.001  # robots moved, text changed
    assert not np.shares_memory(f0, f1)
    env.close()


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs Linux /proc for RSS")
def test_gif_of_thousands_of_frames_streams_with_flat_memory(tmp_path):
    env = um.parallel_env(max_cycles=10**6)
    pol = RandomPolicy(env, seed=0)
    obs, _ = env.reset(seed=0)
    renderer = Renderer(env.world, size=128)
    path = tmp_path / "long.gif"
    rss = {}
    with VideoWriter(path, fps=20) as video:
        for k in range(2500):
            obs, *_ = env.step(pol(obs))
            if not env.agents:
                obs, _ = env.reset()
            video.add(renderer.draw())
            if k in (499, 2499):
                rss[k] = _rss_bytes()
    renderer.close()
    assert video.frames == 2500
    # A leaked frame per step would be 49 kB x 2000 = 98 MB; holding frames for the GIF
    # would be as much. matplotlib's bounded text cache accounts for about 1 MB.
    assert rss[2499] - rss[499] < 15e6, rss
    assert path.read_bytes()[-1:] == b";"
    with Image.open(path) as im:
        im.seek(2499)  # every frame is there
        assert im.size == (128, 128)


def test_save_video_from_env_frames_and_no_overwrite(tmp_path):
    env = um.parallel_env(render_mode="rgb_array", max_cycles=8, kind="mission")
    obs, _ = env.reset(seed=1)
    frames = [env.render()]
    while env.agents:
        obs, *_ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
        frames.append(env.render())
    path = save_video(iter(frames), tmp_path / "ep.gif", fps=5)
    with Image.open(path) as im:
        assert im.n_frames == len(frames) == 9
        im.seek(4)
        got = np.asarray(im.convert("RGB"), dtype=float)
        assert np.abs(got - frames[4]).mean() < 8.0  # one shared palette keeps colours close
    with pytest.raises(ValueError, match="exists"):
        save_video(frames, path)
    save_video(frames[:2], path, overwrite=True)
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        VideoWriter(tmp_path / "ep.avi")
    with pytest.raises(ValueError, match="no frames"):
        save_video([], tmp_path / "none.gif")
    with VideoWriter(tmp_path / "bad.gif") as w, pytest.raises(ValueError, match="uint8"):
        w.add(np.zeros((4, 4, 3), np.float32))


def test_render_without_mode_warns_and_new_terrain_gets_new_background():
    env = um.parallel_env(max_cycles=5)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    env = um.parallel_env(render_mode="rgb_array", terrain="procedural", terrain_randomize=True, max_cycles=5)
    env.reset(seed=0)
    a = env.render()
    env.reset(seed=1)
    b = env.render()
    assert (a != b).any(axis=-1).mean() > 0.2  # the relief itself changed
    env.close()


def test_missing_drawing_library_names_the_extra(monkeypatch):
    import sys

    env = um.parallel_env(render_mode="rgb_array", max_cycles=5)
    env.reset(seed=0)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # makes `import matplotlib` fail
    with pytest.raises(ImportError, match=r"undulating_marl\[render\]"):
        env.render()


def test_mp4_is_written_by_the_render_extra_and_its_absence_names_it(tmp_path, monkeypatch):
    import sys

    import imageio.v2 as iio

    frames = [np.full((32, 48, 3), 40 * k, np.uint8) for k in range(6)]
    path = save_video(frames, tmp_path / "ep.mp4", fps=5)
    assert len(iio.mimread(path)) == 6
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(ImportError, match=r"imageio-ffmpeg.*undulating_marl\[render\]"):
        VideoWriter(tmp_path / "again.mp4")
