"""Rendering: frames, the cropped frame with its legend, GIF streaming over thousands of
frames with flat memory, no overwriting, and a clear error for a missing extra."""

import os

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.envs.rendering import Renderer, VideoWriter, save_video, team_view
from undulating_marl.policies.policies import RandomPolicy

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


def test_team_view_holds_every_robot_and_stays_inside_the_map():
    from undulating_marl.core.terrain import Bounds

    bounds = Bounds(-100.0, 100.0, -100.0, 100.0)
    rng = np.random.default_rng(0)
    pos = rng.uniform(-20.0, 10.0, size=(50, 10, 2)) + [30.0, -5.0]  # steps x robots x 2
    x0, x1, y0, y1 = team_view(pos, bounds, margin=0.1, pad=3.0)
    assert x1 - x0 == pytest.approx(y1 - y0)  # square: the frame's aspect
    span = (pos.reshape(-1, 2).max(0) - pos.reshape(-1, 2).min(0)).max()
    assert x1 - x0 == pytest.approx(span * 1.2 + 6.0)  # a tenth of the side and 3 m each side
    flat = pos.reshape(-1, 2)
    assert (flat[:, 0] >= x0 + 3.0).all() and (flat[:, 0] <= x1 - 3.0).all()
    assert (flat[:, 1] >= y0 + 3.0).all() and (flat[:, 1] <= y1 - 3.0).all()
    # a team at the map's edge: the window moves inside the map, it is not shrunk
    edge = np.array([[95.0, 0.0], [99.0, 4.0]])
    ex0, ex1, ey0, ey1 = team_view(edge, bounds, min_side=20.0)
    assert (ex0, ex1) == (80.0, 100.0) and ey1 - ey0 == 20.0 and ey0 < 0.0 < 4.0 < ey1
    # a team spread over more than the map: the map's extent
    assert team_view([[-100.0, -100.0], [100.0, 100.0]], bounds) == (-100.0, 100.0, -100.0, 100.0)
    with pytest.raises(ValueError, match="no finite"):
        team_view(np.full((3, 2), np.nan), bounds)


def test_cropped_frame_shows_the_team_large_with_a_tilt_colour_bar_and_a_scale_bar():
    import matplotlib

    env = um.parallel_env(max_cycles=50)
    obs, _ = env.reset(seed=0)
    pos = [env.world.robots.pos[0].copy()]
    for _ in range(4):
        obs, *_ = env.step({a: np.ones(2, np.float32) for a in env.agents})
        pos.append(env.world.robots.pos[0].copy())
    view = team_view(np.array(pos), env.world.terrain.bounds)
    plain = Renderer(env.world)
    full = plain.draw()
    framed = Renderer(env.world, view=view, legend=True, title="paper | seed 0")
    frame = framed.draw()
    assert full.shape == (512, 512, 3) and plain.layout.keys() == {"map"}  # the env's frame is as it was
    assert frame.shape[1] == 512 and frame.shape[0] > 560  # the legend strip under the square map
    box = framed.layout
    r0, r1, c0, c1 = box["map"]
    assert r1 <= box["colorbar"][0] and r1 <= box["scalebar"][0]  # the legend lies below the map
    # every robot is inside the map, and the team spans far more of the frame than in the plain one
    px = framed.to_pixels(pos[-1])
    assert (px[:, 0] > c0).all() and (px[:, 0] < c1).all() and (px[:, 1] > r0).all() and (px[:, 1] < r1).all()
    spread = np.ptp(px, axis=0).max()
    assert spread > 2 * np.ptp(plain.to_pixels(pos[-1]), axis=0).max() and spread > 0.6 * (c1 - c0)
    # the colour bar: the robots' colour map from theta = 0 (left) to 0.6 (right)
    b0, b1, k0, k1 = box["colorbar"]
    cmap = matplotlib.colormaps[Renderer.TILT_CMAP]
    for col in (k0 + 3, (k0 + k1) // 2, k1 - 4):
        got = frame[(b0 + b1) // 2, col].astype(float)
        want = np.array(cmap((col + 0.5 - k0) / (k1 - k0))[:3]) * 255
        assert np.abs(got - want).max() < 20, (col, got, want)
    # the scale bar: black, as long on the frame as its length on the map
    s0, s1, k0, k1 = box["scalebar"]
    assert (frame[s0:s1, k0:k1].sum(-1) < 60).mean() > 0.3
    per_m = (c1 - c0) / (view[1] - view[0])
    assert k1 - k0 == pytest.approx(framed.scale_bar_m * per_m, abs=2)
    plain.close()
    framed.close()
    with pytest.raises(ValueError, match="leaves the terrain"):
        Renderer(env.world, view=(-500.0, 0.0, 0.0, 10.0))
    with pytest.raises(ValueError, match="legend=True"):
        Renderer(env.world, title="no strip for it")


def test_gif_palette_keeps_the_colours_asked_for(tmp_path):
    keep = Renderer.legend_colors()
    assert keep.shape == (57, 3) and keep.dtype == np.uint8
    yy, xx = np.mgrid[0:96, 0:128]  # a smooth relief of many colours, and a strip of the colour map
    frame = np.stack([xx * 2, 60 + yy, 255 - xx - yy // 2], axis=-1).astype(np.uint8)
    frame[:4, :len(keep)] = keep[None, :, :]
    path = save_video([frame, frame], tmp_path / "kept.gif", keep_colors=keep)
    with Image.open(path) as im:
        im.seek(1)
        got = np.asarray(im.convert("RGB"))
    assert (got[:4, :len(keep)] == keep[None]).all()  # exactly, not the nearest of the relief's colours
    assert np.abs(got.astype(float) - frame).mean() < 8.0
    with pytest.raises(ValueError, match="keep_colors"):
        VideoWriter(tmp_path / "bad.gif", keep_colors=np.zeros((200, 3), np.uint8))
