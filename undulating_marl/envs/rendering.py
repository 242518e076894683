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

__all__ = ["Renderer", "RenderMixin", "VideoWriter", "save_video", "team_view"]


def _require(module: str, extra: str = "render") -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            f"rendering needs {module!r}; install it with: pip install 'undulating_marl[{extra}]'"
        ) from exc


class Renderer:
    """Draws env 0 of a :class:`undulating_marl.core.world.World`.

    With the defaults it draws the whole map in a ``size`` x ``size`` frame: what the
    envs' ``render()`` returns. Two options make figures of it (``evaluate``'s GIFs use
    both):

    * ``view=(xmin, xmax, ymin, ymax)``: draw only that window of the map (metres), with
      the relief sampled inside it (:func:`team_view` gives one that holds the team over
      a whole episode). Its colours and contour heights are those of the whole map.
    * ``legend=True``: a white strip under the map with a scale bar in metres, the tilt
      colour bar of the robots and the contour interval (and ``title`` above them), so a
      frame is ``size`` wide and taller than ``size``. :attr:`layout` gives where the map,
      the colour bar and the scale bar lie in the frame.
    """

    #: The robots' colour map and its range of tilt theta.
    TILT_CMAP, TILT_MAX = "inferno", 0.6

    def __init__(self, world: Any, human: bool = False, size: int = 512, trail: int = 60,
                 view: Any = None, legend: bool = False, title: str | None = None):
        self.world = world
        self.human = human
        mpl = _require("matplotlib")
        if not human:
            mpl.use("Agg", force=False)
        plt = _require("matplotlib.pyplot")
        from matplotlib.colors import LightSource

        self.plt = plt
        dpi = 100
        b = world.terrain.bounds
        self.view = (b.xmin, b.xmax, b.ymin, b.ymax) if view is None else _check_view(view, b)
        self.legend = bool(legend)
        if title is not None and not legend:
            raise ValueError("Renderer: a title is drawn in the legend strip; pass legend=True with it")
        x0, x1, y0, y1 = self.view
        if view is None and not legend:  # the envs' render(): the whole map, as it always was
            self.fig, self.ax = plt.subplots(figsize=(size / dpi, size / dpi), dpi=dpi)
            xs, ys, z = world.terrain.sample_grid(160, 160)
            shade = LightSource(azdeg=315, altdeg=45).shade(z, cmap=plt.cm.gist_earth, vert_exag=3,
                                                            blend_mode="soft")
            self.ax.imshow(shade, origin="lower", extent=(b.xmin, b.xmax, b.ymin, b.ymax))
            self.ax.contour(xs, ys, z, levels=12, colors="k", linewidths=0.3, alpha=0.5)
            self.contour_step: float | None = None
        else:
            self._framed_axes(plt, size, dpi)
            self.contour_step = self._window_relief(plt, LightSource)
        wp = world.task_cfg.waypoints
        if world.task_cfg.kind == "mission":
            self.ax.plot(np.r_[wp[:, 0], wp[:1, 0]], np.r_[wp[:, 1], wp[:1, 1]], "w--", lw=0.8)
            self.ax.scatter(wp[:, 0], wp[:, 1], marker="x", c="w", s=25)
        # Moving parts are "animated": left out of the full draw, drawn over a cached
        # background each frame (blitting), so a frame costs only what changes.
        self.targets = self.ax.scatter([], [], marker="+", c="k", s=30, animated=True)
        self.robots = self.ax.scatter([], [], marker=(3, 0, 0), c=[], cmap=self.TILT_CMAP, vmin=0,
                                      vmax=self.TILT_MAX, s=70, edgecolors="w", linewidths=0.5, animated=True)
        self.trails = [self.ax.plot([], [], "-", lw=0.7, color="w", alpha=0.6, animated=True)[0]
                       for _ in range(world.n)]
        self.history: deque = deque(maxlen=trail)
        self.text = self.ax.text(0.02, 0.98, "", transform=self.ax.transAxes, va="top", fontsize=8,
                                 color="w", family="monospace", animated=True)
        self._background: Any = None
        self._terrain = world.terrain
        self._cax: Any = None
        self._scalebar: Any = None
        self.scale_bar_m: float | None = None
        """The scale bar's length (m), with ``legend``."""
        self.ax.set_xlim(x0, x1)
        self.ax.set_ylim(y0, y1)
        self.ax.set_xticks([])
        self.ax.set_yticks([])
        if view is None and not legend:
            self.fig.tight_layout(pad=0.2)
        else:
            self._legend_strip(title)
        if human:
            plt.ion()
            plt.show(block=False)

    def _framed_axes(self, plt: Any, size: int, dpi: int) -> None:
        """The map's axes for a window (and the legend strip under it): as wide as the
        frame less a small margin, as high as the window's aspect asks."""
        x0, x1, y0, y1 = self.view
        pad = max(2, round(size / 128))
        map_w = size - 2 * pad
        map_h = max(1, round(map_w * (y1 - y0) / (x1 - x0)))
        strip = round(0.19 * size) if self.legend else 0
        width, height = size, map_h + 2 * pad + strip
        self.fig = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        self._px = (width, height, pad, strip)
        self.ax = self.fig.add_axes((pad / width, (strip + pad) / height, map_w / width, map_h / height))
        self.ax.set_aspect("auto")

    def _window_relief(self, plt: Any, light_source: Any) -> float:
        """Relief and contours inside the view, with the whole map's colour range and
        contour heights; returns the contour interval (m)."""
        import warnings

        from matplotlib.ticker import MaxNLocator

        terrain = self.world.terrain
        b = terrain.bounds
        x0, x1, y0, y1 = self.view
        _, _, whole = terrain.sample_grid(160, 160)
        lo, hi = float(np.min(whole)), float(np.max(whole))
        xs, ys = np.linspace(x0, x1, 160), np.linspace(y0, y1, 160)
        gx, gy = np.meshgrid(xs, ys)
        z = np.asarray(terrain.height(gx, gy), dtype=float)
        # one grid step of the window is shorter than one of the whole map: exaggerate the
        # relief by as much, so that a slope shades as it does on the whole map
        exag = 3.0 * (b.xmax - b.xmin) / (x1 - x0)
        shade = light_source(azdeg=315, altdeg=45).shade(z, cmap=plt.cm.gist_earth, vert_exag=exag,
                                                         blend_mode="soft", vmin=lo, vmax=hi)
        self.ax.imshow(shade, origin="lower", extent=(x0, x1, y0, y1), aspect="auto")
        levels = MaxNLocator(13).tick_values(lo, hi)
        with warnings.catch_warnings():  # a flat window may hold none of the map's levels
            warnings.simplefilter("ignore", UserWarning)
            self.ax.contour(xs, ys, z, levels=levels, colors="k", linewidths=0.3, alpha=0.5)
        return float(levels[1] - levels[0])

    def _legend_strip(self, title: str | None) -> None:
        """The strip under the map: title, a scale bar (metres, drawn on the map's own
        horizontal scale) and the robots' tilt colour bar."""
        if not self.legend:
            return
        width, height, pad, strip = self._px
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        x0, x1, _, _ = self.view
        map_w = width - 2 * pad
        band = self.fig.add_axes((pad / width, 0.0, map_w / width, strip / height))
        band.set_xlim(x0, x1)
        band.set_ylim(0.0, 1.0)
        band.axis("off")
        if title:
            band.text(x0, 0.93, title, va="top", ha="left", fontsize=8)
        length = self.scale_bar_m = _nice_length(0.2 * (x1 - x0))
        left = x0 + 0.02 * (x1 - x0)
        band.plot([left, left + length], [0.45, 0.45], color="k", lw=3, solid_capstyle="butt")
        for x in (left, left + length):
            band.plot([x, x], [0.38, 0.52], color="k", lw=1)
        band.text(left + 0.5 * length, 0.27, f"{length:g} m", ha="center", va="top", fontsize=8)
        if self.contour_step is not None:
            band.text(left + length + 0.03 * (x1 - x0), 0.45, f"contours every {self.contour_step:g} m",
                      va="center", ha="left", fontsize=7, color="k")
        cax = self.fig.add_axes(((pad + 0.58 * map_w) / width, 0.42 * strip / height, 0.4 * map_w / width,
                                 0.14 * strip / height))
        bar = self.fig.colorbar(ScalarMappable(Normalize(0.0, self.TILT_MAX), cmap=self.TILT_CMAP), cax=cax,
                                orientation="horizontal")
        bar.set_ticks([0.0, 0.2, 0.4, 0.6])
        bar.ax.tick_params(labelsize=7, length=2, pad=1)
        bar.set_label("robot tilt \u03b8 (paper's |e_z|)", fontsize=7, labelpad=1)
        self._cax, self._scalebar = cax, (band, (left, left + length), (0.38, 0.52))

    @classmethod
    def legend_colors(cls, n: int = 48) -> np.ndarray:
        """(n + 9, 3) uint8: ``n`` colours of the tilt colour map and nine greys, for a
        GIF's palette (:class:`VideoWriter` ``keep_colors``), so that the robots and the
        colour bar keep their colours."""
        import matplotlib

        ramp = matplotlib.colormaps[cls.TILT_CMAP](np.linspace(0.0, 1.0, n))[:, :3]
        greys = np.repeat(np.linspace(0.0, 1.0, 9)[:, None], 3, axis=1)
        return np.round(np.vstack([ramp, greys]) * 255.0).astype(np.uint8)

    @property
    def layout(self) -> dict[str, tuple[int, int, int, int]]:
        """Where the parts lie in a frame, each ``(row0, row1, col0, col1)`` (pixels,
        ``frame[row0:row1, col0:col1]``): ``map``, and with ``legend`` the tilt
        ``colorbar`` and the ``scalebar``."""
        height = self.fig.canvas.get_width_height()[1]
        out = {"map": _frame_box(self.ax, height)}
        if self._cax is not None:
            band, xs, ys = self._scalebar
            out["colorbar"] = _frame_box(self._cax, height)
            out["scalebar"] = _frame_box_data(band, xs, ys, height)
        return out

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """Map points (..., 2) in metres -> (..., 2) ``(column, row)`` pixels of a frame."""
        xy = np.asarray(xy, dtype=float)
        disp = self.ax.transData.transform(xy.reshape(-1, 2))
        height = self.fig.canvas.get_width_height()[1]
        return np.stack([disp[:, 0], height - disp[:, 1]], axis=-1).reshape(xy.shape)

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


def _check_view(view: Any, bounds: Any) -> tuple[float, float, float, float]:
    """``(xmin, xmax, ymin, ymax)`` as floats, a window of positive size inside ``bounds``."""
    try:
        x0, x1, y0, y1 = (float(v) for v in view)
    except (TypeError, ValueError):
        raise ValueError(f"Renderer view must be (xmin, xmax, ymin, ymax) in metres, got {view!r}") from None
    if not all(np.isfinite((x0, x1, y0, y1))) or x1 <= x0 or y1 <= y0:
        raise ValueError(f"Renderer view {view!r} must be finite with xmin < xmax and ymin < ymax")
    tol = 1e-6 * max(bounds.xmax - bounds.xmin, bounds.ymax - bounds.ymin)
    if x0 < bounds.xmin - tol or x1 > bounds.xmax + tol or y0 < bounds.ymin - tol or y1 > bounds.ymax + tol:
        raise ValueError(f"Renderer view {view!r} leaves the terrain's bounds "
                         f"({bounds.xmin}, {bounds.xmax}, {bounds.ymin}, {bounds.ymax})")
    return x0, x1, y0, y1


def team_view(positions: Any, bounds: Any, margin: float = 0.1, pad: float = 3.0,
              min_side: float = 20.0) -> tuple[float, float, float, float]:
    """A square window ``(xmin, xmax, ymin, ymax)`` (m) for :class:`Renderer` that holds
    every point of ``positions`` (..., 2), e.g. every robot at every step of an episode
    (``run_episode(..., keep_positions=True)["positions"]``): their bounding box widened by
    ``margin`` of its side on each side plus ``pad`` metres, at least ``min_side``, moved
    (not shrunk) to lie inside the terrain's ``bounds``. One window for the whole episode,
    so the zoom of a GIF does not jitter. Where it would be larger than the map, each axis
    is the map's extent (then it is not square)."""
    pts = np.asarray(positions, dtype=float).reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        raise ValueError("team_view: no finite positions")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    side = max(float((hi - lo).max()) * (1.0 + 2.0 * margin) + 2.0 * pad, min_side)
    out = []
    for c, a, b in zip((lo + hi) / 2.0, (bounds.xmin, bounds.ymin), (bounds.xmax, bounds.ymax), strict=True):
        s = min(side, b - a)
        start = min(max(c - s / 2.0, a), b - s)
        out += [float(start), float(start + s)]
    return out[0], out[1], out[2], out[3]


def _nice_length(target: float) -> float:
    """The largest 1, 2 or 5 x 10^k not above ``target`` (a scale bar's length)."""
    e = 10.0 ** np.floor(np.log10(target))
    return float(next(m * e for m in (5.0, 2.0, 1.0) if m * e <= target))


def _frame_box(ax: Any, height: int) -> tuple[int, int, int, int]:
    """``(row0, row1, col0, col1)`` of an axes in a frame ``height`` pixels high."""
    bb = ax.get_window_extent()
    return int(round(height - bb.y1)), int(round(height - bb.y0)), int(round(bb.x0)), int(round(bb.x1))


def _frame_box_data(ax: Any, xs: tuple[float, float], ys: tuple[float, float], height: int) -> tuple[int, ...]:
    (c0, r1), (c1, r0) = ax.transData.transform([(xs[0], ys[0]), (xs[1], ys[1])])
    return int(round(height - r0)), int(round(height - r1)), int(round(c0)), int(round(c1))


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
    dominates every frame, so it fits them all); ``keep_colors`` (k, 3) uint8, at most
    128, are put in that palette as they are (e.g. a colour map's, so that colours that
    carry a value, like the robots' tilt, stay true to their colour bar:
    :meth:`Renderer.legend_colors`) and the first frame fills the rest. MP4 needs
    ``imageio-ffmpeg`` (in the ``render`` extra). Refuses to replace an existing file
    unless ``overwrite=True``. Use as a context manager.
    """

    def __init__(self, path: str | os.PathLike, fps: int = 10, overwrite: bool = False,
                 keep_colors: Any = None):
        self.path = os.fspath(path)
        if keep_colors is not None:
            keep_colors = np.asarray(keep_colors)
            if (keep_colors.ndim != 2 or keep_colors.shape[1] != 3 or not 0 < len(keep_colors) <= 128
                    or keep_colors.dtype != np.uint8):
                raise ValueError(f"keep_colors must be (k, 3) uint8 with 1 <= k <= 128, got {keep_colors.shape} "
                                 f"{keep_colors.dtype}")
        self.keep_colors = keep_colors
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
            if self.keep_colors is None:
                self._palette = img.quantize(colors=256, dither=self._image.Dither.NONE)
            else:
                base = img.quantize(colors=256 - len(self.keep_colors), dither=self._image.Dither.NONE)
                entries = list(base.getpalette() or [])[:3 * (256 - len(self.keep_colors))]
                entries += self.keep_colors.ravel().tolist()
                self._palette = self._image.new("P", (1, 1))
                self._palette.putpalette(entries + [0] * (768 - len(entries)))
            q = img.quantize(palette=self._palette, dither=self._image.Dither.NONE)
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


def save_video(frames: Any, path: str | os.PathLike, fps: int = 10, overwrite: bool = False,
               keep_colors: Any = None) -> str:
    """Write RGB frames (any iterable, e.g. a generator) to ``path`` (.gif or .mp4),
    streaming them through :class:`VideoWriter` (``keep_colors``: colours the GIF's
    palette keeps exactly). Refuses to replace a file unless asked."""
    with VideoWriter(path, fps=fps, overwrite=overwrite, keep_colors=keep_colors) as w:
        for f in frames:
            w.add(f)
        if w.frames == 0:
            raise ValueError("save_video: no frames")
    return w.path
