"""Drawing the world with matplotlib (imported only when rendering).

Shaded relief of the terrain with contours, robots as oriented triangles coloured by
tilt theta, their targets, the waypoints and trails, and the current P(k), Q(k) and
step. One figure is reused for every frame: artists are updated in place, so memory
stays flat over long episodes. :class:`VideoWriter` streams frames to a GIF or MP4
(:func:`save_video` for an iterable of frames).
"""

from __future__ import annotations

import os
from collections import deque
from typing import Any

import numpy as np

__all__ = ["Renderer", "RenderMixin", "VideoWriter", "save_video"]


def _require(module: str, extra: str = "render") -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            f"rendering needs {module!r}; install it with: pip install 'undulating_marl[{extra}]'"
        ) from exc


class Renderer:
    """Draws env 0 of a :class:`undulating_marl.core.world.World`."""

    def __init__(self, world: Any, human: bool = False, size: int = 512, trail: int = 60):
        self.world = world
        self.human = human
        mpl = _require("matplotlib")
        if not human:
            mpl.use("Agg", force=False)
        plt = _require("matplotlib.pyplot")
        from matplotlib.colors import LightSource

        self.plt = plt
        dpi = 100
        self.fig, self.ax = plt.subplots(figsize=(size / dpi, size / dpi), dpi=dpi)
        b = world.terrain.bounds
        xs, ys, z = world.terrain.sample_grid(160, 160)
        shade = LightSource(azdeg=315, altdeg=45).shade(z, cmap=plt.cm.gist_earth, vert_exag=3, blend_mode="soft")
        self.ax.imshow(shade, origin="lower", extent=(b.xmin, b.xmax, b.ymin, b.ymax))
        self.ax.contour(xs, ys, z, levels=12, colors="k", linewidths=0.3, alpha=0.5)
        wp = world.task_cfg.waypoints
        if world.task_cfg.kind == "mission":
            self.ax.plot(np.r_[wp[:, 0], wp[:1, 0]], np.r_[wp[:, 1], wp[:1, 1]], "w--", lw=0.8)
            self.ax.scatter(wp[:, 0], wp[:, 1], marker="x", c="w", s=25)
        # Moving parts are "animated": left out of the full draw, drawn over a cached
        # background each frame (blitting), so a frame costs only what changes.
        self.targets = self.ax.scatter([], [], marker="+", c="k", s=30, animated=True)
        self.robots = self.ax.scatter([], [], marker=(3, 0, 0), c=[], cmap="inferno", vmin=0, vmax=0.6,
                                      s=70, edgecolors="w", linewidths=0.5, animated=True)
        self.trails = [self.ax.plot([], [], "-", lw=0.7, color="w", alpha=0.6, animated=True)[0]
                       for _ in range(world.n)]
        self.history: deque = deque(maxlen=trail)
        self.text = self.ax.text(0.02, 0.98, "", transform=self.ax.transAxes, va="top", fontsize=8,
                                 color="w", family="monospace", animated=True)
        self._background: Any = None
        self._terrain = world.terrain
        self.ax.set_xlim(b.xmin, b.xmax)
        self.ax.set_ylim(b.ymin, b.ymax)
        self.ax.set_xticks([])
        self.ax.set_yticks([])
        self.fig.tight_layout(pad=0.2)
        if human:
            plt.ion()
            plt.show(block=False)

    def draw(self) -> np.ndarray:
        w = self.world
        r = w.robots
        pos = r.pos[0]
        self.history.append(pos.copy())
        from undulating_marl.core.robot import theta_at

        theta = theta_at(r.grad[0], r.psi[0])
        self.robots.set_offsets(pos)
        self.robots.set_array(theta)
        # rotate each triangle marker: matplotlib markers cannot rotate per point, so use
        # paths via set_paths on a regular-polygon template
        from matplotlib.markers import MarkerStyle

        paths = []
        for psi in r.psi[0]:
            m = MarkerStyle((3, 0, np.degrees(psi) - 90.0))
            paths.append(m.get_path().transformed(m.get_transform()))
        self.robots.set_paths(paths)
        self.targets.set_offsets(w.task.targets[0])
        hist = np.array(self.history)
        for i, line in enumerate(self.trails):
            line.set_data(hist[:, i, 0], hist[:, i, 1])
        m = w.measures()
        phase = ["gathering", "path following", "done"][int(m["phase"][0])]
        self.text.set_text(f"step {int(w.steps[0])}  {phase}\nP {m['P'][0]:7.2f} m\nQ {m['Q'][0]:7.2f} m")
        canvas = self.fig.canvas
        if self._terrain is not w.terrain:  # terrain redrawn at reset (terrain_randomize)
            raise RuntimeError("the world's terrain changed; make a new Renderer")
        if self._background is None:
            canvas.draw()
            self._background = canvas.copy_from_bbox(self.fig.bbox)
        canvas.restore_region(self._background)
        for artist in (*self.trails, self.targets, self.robots, self.text):
            self.ax.draw_artist(artist)
        frame = np.asarray(canvas.buffer_rgba())[..., :3].copy()
        if self.human:
            canvas.blit(self.fig.bbox)
            canvas.flush_events()
        return frame

    @property
    def terrain(self) -> Any:
        """The terrain drawn in the background."""
        return self._terrain

    def close(self) -> None:
        self.plt.close(self.fig)


class RenderMixin:
    """``render()``, ``close()`` and pickling for an env that has ``world``,
    ``render_mode`` and ``_renderer`` (the PettingZoo and the Gymnasium env)."""

    world: Any
    render_mode: str | None
    _renderer: Any

    #: The render modes every env of this package offers.
    RENDER_MODES = (None, "human", "rgb_array")

    def _set_render_mode(self, render_mode: str | None) -> None:
        """Check and keep ``render_mode``; the renderer is made on the first ``render()``."""
        if render_mode not in self.RENDER_MODES:
            raise ValueError(f"render_mode must be None, 'human' or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._renderer = None

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self.world.current is None:
            raise RuntimeError("call reset() before render()")
        if self._renderer is not None and self._renderer.terrain is not self.world.terrain:
            self._renderer.close()  # a new terrain was drawn at reset
            self._renderer = None
        if self._renderer is None:
            self._renderer = Renderer(self.world, human=self.render_mode == "human")
        frame = self._renderer.draw()
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_renderer"] = None  # a figure does not pickle; a new one is made on demand
        return state


class VideoWriter:
    """Streams RGB frames to a GIF or MP4 file, one at a time, so memory stays flat
    however long the episode (frames are never held in a list).

    GIF frames share one 256-colour palette taken from the first frame (the terrain
    dominates every frame, so it fits them all); MP4 needs ``imageio-ffmpeg`` (in the
``render`` extra). Refuses
    to replace an existing file unless ``overwrite=True``. Use as a context manager.
    """

    def __init__(self, path: str | os.PathLike, fps: int = 10, overwrite: bool = False):
        self.path = os.fspath(path)
        if not self.path.endswith((".gif", ".mp4")):
            raise ValueError(f"video path must end in .gif or .mp4, got {self.path!r}")
        if not isinstance(fps, int) or isinstance(fps, bool) or fps < 1:
            raise ValueError(f"fps must be a positive int, got {fps!r}")
        if os.path.exists(self.path) and not overwrite:
            raise ValueError(f"{self.path!r} exists; pass overwrite=True to replace it")
        self.fps = fps
        self.frames = 0
        self._shape: tuple[int, ...] | None = None
        self._file: Any = None
        self._palette: Any = None
        self._mp4: Any = None
        if self.path.endswith(".mp4"):
            try:
                import imageio_ffmpeg  # noqa: F401  (its wheel ships the FFmpeg binary)
            except ImportError as exc:
                raise ImportError("writing MP4 needs imageio-ffmpeg, which the render extra brings: "
                                  "pip install 'undulating_marl[render]' (or write a .gif)") from exc
            self._mp4 = _require("imageio.v2").get_writer(self.path, fps=fps, macro_block_size=1)
        else:
            self._image = _require("PIL.Image")
            self._gif = _require("PIL.GifImagePlugin")

    def add(self, frame: np.ndarray) -> None:
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"frames must be (H, W, 3) uint8 arrays, got {frame.shape} {frame.dtype}")
        if self._shape is None:
            self._shape = frame.shape
        elif frame.shape != self._shape:
            raise ValueError(f"frame {self.frames} has shape {frame.shape}, the first had {self._shape}")
        if self._mp4 is not None:
            self._mp4.append_data(frame)
        else:
            self._add_gif(frame)
        self.frames += 1

    def _add_gif(self, frame: np.ndarray) -> None:
        img = self._image.fromarray(frame, "RGB")
        ms = max(int(round(1000 / self.fps)), 10)
        if self._palette is None:
            self._palette = img.quantize(colors=256, dither=self._image.Dither.NONE)
            q = self._palette
            header, _ = self._gif.getheader(q, info={"loop": 0, "duration": ms})
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
            for chunk in header:
                self._file.write(chunk)
        else:
            q = img.quantize(palette=self._palette, dither=self._image.Dither.NONE)
        for chunk in self._gif.getdata(q, duration=ms):
            self._file.write(chunk)

    def close(self) -> str:
        if self._mp4 is not None:
            self._mp4.close()
            self._mp4 = None
        elif self._file is not None:
            self._file.write(b";")  # GIF trailer
            self._file.close()
            self._file = None
        return self.path

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def save_video(frames: Any, path: str | os.PathLike, fps: int = 10, overwrite: bool = False) -> str:
    """Write RGB frames (any iterable, e.g. a generator) to ``path`` (.gif or .mp4),
    streaming them through :class:`VideoWriter`. Refuses to replace a file unless asked."""
    with VideoWriter(path, fps=fps, overwrite=overwrite) as w:
        for f in frames:
            w.add(f)
        if w.frames == 0:
            raise ValueError("save_video: no frames")
    return w.path
