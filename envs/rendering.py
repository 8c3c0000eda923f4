"""Pictures of episodes: MuJoCo offscreen frames and top-down matplotlib drawings of instances.

``MujocoRenderer`` draws what the simulator holds, zones coloured by their state. ``draw_instance``
draws an instance (and optionally trajectories and a visiting order) in the style of the paper's
Figure 5 (left); the evaluation's figures reuse it.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import sys
import threading
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from ._io import atomic_path
from .instances import ARENA_HALF_SIZE, ZONE_RADIUS, Instance
from .world import load_model_xml

if TYPE_CHECKING:  # matplotlib loads only when something is drawn
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ._batch import TaskBatch
    from .rules import TaskState

__all__ = ["COLOUR_RGBA", "MujocoRenderer", "offscreen_renderer", "draw_instance", "save_figure", "save_frame"]

COLOUR_RGBA = np.array([[0.15, 0.35, 0.95, 0.9], [0.15, 0.75, 0.25, 0.9], [0.9, 0.15, 0.15, 0.9]])
"""ColourMatch colours 0 = blue, 1 = green, 2 = red."""
_UNVISITED_RGBA = np.array([0.95, 0.6, 0.1, 0.9])
_VISITED_RGBA = np.array([0.2, 0.2, 0.2, 0.85])
"""Entered zones: dark and nearly opaque, so they stay clearly marked on the light floor (a pale
translucent grey was nearly invisible in the videos)."""
_ZONE_Z = 0.011


def _render_model_xml(n_zones: int) -> str:
    """The physics MJCF plus ``n_zones`` visual-only mocap zone cylinders."""
    bodies = "\n".join(
        f'    <body name="zone{i}" mocap="true" pos="0 0 -1"><geom name="zone{i}" class="zone"/></body>'
        for i in range(n_zones)
    )
    return load_model_xml().replace("</worldbody>", bodies + "\n  </worldbody>")


HEADLESS_BACKENDS = ("egl", "osmesa")
"""Offscreen OpenGL backends tried, in this order, on a Linux machine with no display."""

_CONTEXT_CHOICE = threading.Lock()


def _headless() -> bool:
    """MuJoCo's own choice of GL backend would fail: Linux, no display, and MUJOCO_GL not set."""
    chosen = os.environ.get("MUJOCO_GL") or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    return sys.platform.startswith("linux") and not chosen


def _context_class(backend: str) -> Any:
    """MuJoCo's GL context class for ``backend`` (``egl`` or ``osmesa``). Importing it sets
    ``PYOPENGL_PLATFORM`` (PyOpenGL reads it once, at its own first import); the process
    environment is put back as it was, so that the choice stays this renderer's."""
    before = os.environ.get("PYOPENGL_PLATFORM")
    try:
        return importlib.import_module(f"mujoco.{backend}").GLContext
    finally:
        if before is None:
            os.environ.pop("PYOPENGL_PLATFORM", None)
        else:
            os.environ["PYOPENGL_PLATFORM"] = before


@contextlib.contextmanager
def _renderers_use(context_class: Any) -> Iterator[None]:
    """``mujoco.Renderer`` builds its context from ``gl_context.GLContext``, the class MuJoCo picked
    from ``MUJOCO_GL`` at import; for one construction it uses ``context_class`` instead (the
    renderer keeps the context it made, so nothing else sees the swap)."""
    from mujoco.rendering.classic import gl_context

    with _CONTEXT_CHOICE:
        chosen = gl_context.GLContext
        gl_context.GLContext = context_class
        try:
            yield
        finally:
            gl_context.GLContext = chosen


def offscreen_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A ``mujoco.Renderer`` that works without a display and without the caller setting anything.

    Where ``MUJOCO_GL`` is set or a display is there, MuJoCo's own choice is used. On a headless
    Linux machine (where MuJoCo would pick GLFW and fail), the first of :data:`HEADLESS_BACKENDS`
    that makes a context is; ``os.environ`` is left as it was."""
    if not _headless():
        return mujoco.Renderer(model, height=height, width=width)
    failures = []
    for backend in HEADLESS_BACKENDS:
        try:
            with _renderers_use(_context_class(backend)):
                return mujoco.Renderer(model, height=height, width=width)
        except Exception as error:  # a missing library raises ImportError, OSError or a GL error
            failures.append(f"{backend}: {str(error).splitlines()[0] if str(error) else type(error).__name__}")
    raise RuntimeError(
        f"no offscreen OpenGL backend works on this machine ({'; '.join(failures)}): install EGL "
        "(Debian: libegl1) or OSMesa (libosmesa6), or set MUJOCO_GL to a backend that works"
    )


class MujocoRenderer:
    """Offscreen RGB frames of one row of a :class:`~envs._batch.TaskBatch`, from a top camera."""

    def __init__(self, n_zones: int, width: int = 480, height: int = 480) -> None:
        self.model = mujoco.MjModel.from_xml_string(_render_model_xml(n_zones))
        self.data = mujoco.MjData(self.model)
        self._zone_mocap = np.array([self.model.body(f"zone{i}").mocapid[0] for i in range(n_zones)])
        self._zone_geoms = np.array([self.model.geom(f"zone{i}").id for i in range(n_zones)])
        self._camera = self.model.camera("top").id
        self._renderer = offscreen_renderer(self.model, height, width)

    @staticmethod
    def zone_colours(state: TaskState, row: int) -> np.ndarray:
        """[N, 4] RGBA of each zone from row ``row`` of a :class:`~envs.rules.TaskState`."""
        if state.colours is not None:
            assert state.cooldown is not None  # rules.initial_state gives colours and cooldowns together
            rgba = COLOUR_RGBA[state.colours[row]].copy()
            rgba[state.cooldown[row] > 0, 3] = 0.45  # cooling down: faded
            return rgba
        return np.where(state.visited[row][:, None], _VISITED_RGBA, _UNVISITED_RGBA)

    def render(self, batch: TaskBatch, row: int) -> np.ndarray:
        """[H, W, 3] uint8 frame."""
        state = batch.state
        if state is None:
            raise RuntimeError("reset the batch before rendering it: it has no state yet")
        mujoco.mj_setState(self.model, self.data, batch.physics[row], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        zones = state.zones[row]
        self.data.mocap_pos[self._zone_mocap, :2] = zones
        self.data.mocap_pos[self._zone_mocap, 2] = _ZONE_Z
        self.model.geom_rgba[self._zone_geoms] = self.zone_colours(state, row)
        mujoco.mj_forward(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self._camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()


def draw_instance(
    instance: Instance,
    ax: Axes | None = None,
    *,
    trajectories: dict[str, np.ndarray] | Sequence[np.ndarray] | None = None,
    order: Sequence[int] | None = None,
    title: str | None = None,
) -> Axes:
    """Top-down drawing of an instance: arena, zones (numbered), robot start and heading.

    Args:
        trajectories: [T, 2] robot paths, as a list or a {label: path} dict.
        order: a visiting order to draw as dashed straight legs from the start.
    Returns the matplotlib ``Axes``.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5), dpi=100)
    half = ARENA_HALF_SIZE
    ax.add_patch(Rectangle((-half, -half), 2 * half, 2 * half, fill=False, lw=1, ec="0.6"))
    for i, (x, y) in enumerate(instance.zones):
        colour = COLOUR_RGBA[instance.colours[i], :3] if instance.colours is not None else (0.95, 0.6, 0.1)
        ax.add_patch(Circle((x, y), ZONE_RADIUS, fc=colour, ec="k", lw=0.6, alpha=0.8, zorder=2))
        label = str(i) if instance.deadlines is None else f"{i}\n{instance.deadlines[i]}"
        ax.text(x, y, label, ha="center", va="center", fontsize=6, zorder=3)
    x0, y0 = instance.robot_xy
    ax.plot([x0], [y0], "k^", ms=7, zorder=4, label="start")
    ax.arrow(
        x0, y0, 0.3 * np.cos(instance.robot_yaw), 0.3 * np.sin(instance.robot_yaw), width=0.02, color="k", zorder=4
    )
    if order is not None:
        points = np.vstack([instance.robot_xy, instance.zones[list(order)]])
        ax.plot(points[:, 0], points[:, 1], "--", color="0.4", lw=0.8, zorder=1, label="plan")
    reach = half  # the view holds the arena and every path, one that leaves the arena included
    if trajectories is not None:
        items: Iterable[tuple[str | None, np.ndarray]] = (
            trajectories.items() if isinstance(trajectories, dict) else ((None, path) for path in trajectories)
        )
        for path_label, path in items:
            path = np.asarray(path)
            ax.plot(path[:, 0], path[:, 1], lw=1.2, zorder=5, label=path_label)
            if len(path):
                reach = max(reach, float(np.abs(path).max()))
    ax.set_xlim(-reach - 0.2, reach + 0.2)
    ax.set_ylim(-reach - 0.2, reach + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{instance.task}, seed {instance.seed}")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=7)
    return ax


def save_figure(fig: Figure, path: str | Path, vector: tuple[str, ...] = ()) -> Path:
    """Save a matplotlib figure as PNG atomically (:func:`envs._io.atomic_path`), and in each
    ``vector`` format (``pdf``, ``svg``) beside it under the same name; returns the PNG's path."""
    path = Path(path)
    for fmt in ("png", *vector):
        target = path if fmt == "png" else path.with_suffix(f".{fmt}")
        with atomic_path(target, suffix=f".{fmt}") as tmp:
            fig.savefig(tmp, format=fmt, bbox_inches="tight")
    return path


def save_frame(frame: np.ndarray, path: str | Path) -> Path:
    """Save an [H, W, 3] uint8 frame as PNG atomically."""
    import matplotlib.image

    with atomic_path(path, suffix=".png") as tmp:
        matplotlib.image.imsave(tmp, frame, format="png")
    return Path(path)
