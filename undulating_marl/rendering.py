"""Drawing the world with matplotlib (imported only when rendering).

Shaded relief of the terrain with contours, robots as oriented triangles coloured by
tilt theta, their targets, the waypoints and trails, and the current P(k), Q(k) and
step. One figure is reused for every frame: artists are updated in place, so memory
stays flat over long episodes. :func:`save_video` writes frames to a GIF or MP4.
"""

from __future__ import annotations

import os
from collections import deque
from typing import Any

import numpy as np

__all__ = ["Renderer", "save_video"]


def _require(module: str, extra: str = "render") -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            f"rendering needs {module!r}; install it with: pip install 'undulating_marl[{extra}]'"
        ) from exc


class Renderer:
    """Draws env 0 of a :class:`undulating_marl.world.World`."""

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
        self.targets = self.ax.scatter([], [], marker="+", c="k", s=30)
        self.robots = self.ax.scatter([], [], marker=(3, 0, 0), c=[], cmap="inferno", vmin=0, vmax=0.6,
                                      s=70, edgecolors="w", linewidths=0.5)
        self.trails = [self.ax.plot([], [], "-", lw=0.7, color="w", alpha=0.6)[0] for _ in range(world.n)]
        self.history: deque = deque(maxlen=trail)
        self.text = self.ax.text(0.02, 0.98, "", transform=self.ax.transAxes, va="top", fontsize=8,
                                 color="w", family="monospace")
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
        from undulating_marl.robot import theta_at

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
        self.fig.canvas.draw()
        frame = np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()
        if self.human:
            self.fig.canvas.flush_events()
        return frame

    def close(self) -> None:
        self.plt.close(self.fig)


def save_video(frames: list[np.ndarray], path: str | os.PathLike, fps: int = 10, overwrite: bool = False) -> str:
    """Write RGB frames to ``path`` (.gif or .mp4). Refuses to replace a file unless asked."""
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise ValueError(f"{path!r} exists; pass overwrite=True to replace it")
    if not frames:
        raise ValueError("save_video: no frames")
    imageio = _require("imageio.v2")
    if path.endswith(".gif"):
        imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    elif path.endswith(".mp4"):
        _require("imageio_ffmpeg", extra="render")
        imageio.mimsave(path, frames, fps=fps)
    else:
        raise ValueError(f"video path must end in .gif or .mp4, got {path!r}")
    return path
