"""Offscreen-rendered evaluation videos and stills of crowd-navigation episodes.

Frames come from the task's own MuJoCo model, drawn by MuJoCo's offscreen renderer (EGL when
there is no display; see `ensure_gl_backend`) from a *render-only* copy of the model and its own
`MjData`, so rendering never touches the simulation. An episode is first recorded (pure data,
`Recording`: the agents' positions after every physics substep, radii, goals, events and the
policy's overlays), then rendered at any frame rate: a frame at time t interpolates linearly
between the recorded substep states (10 per 0.25 s control step in dynamic mode; in kinematic
mode motion is exactly linear within the single physics step, so interpolation is exact).

What a frame shows: the floor grid, humans in distinct colours (`scr_mj.arena.human_color`) with
their numbers, the robot in its colour, velocity arrows, the robot's goal as a red star and the
humans' goals as small discs of their colour, fading trails of past positions, a line with the
time and the control step, the policy's name, the policy's per-human overlays, and an outcome
banner once the episode is over.

Frame count. A video of an episode of duration T (= steps x control timestep) at ``fps`` frames
per simulated second has ``ceil(T * fps) + 1`` frames at times ``0, 1/fps, ...`` with the last
one at exactly T, then ``round(hold * fps)`` copies of the final frame (outcome banner). When
``fps * control_timestep`` is an integer f (the default 20 fps: f = 5) that is
``steps * f + 1 + hold frames``. Videos play in real time (``fps`` playback frames per second).

Overlay protocol (for learned policies: attention weights now, empowerment maps later). A policy
may define ``overlay(env)``; after every control step the recorder calls it and stores what it
returns with that step. It must describe the decision of the policy's latest ``act`` call (the
one whose action the step just executed: ``env`` is already in the post-step state, so return
values cached in ``act``). It returns ``None``, a sequence of `HumanOverlay` or a `FrameOverlay`
(per-human overlays plus a caption line). The overlay of the decision taken at t_k is shown on
the frames of [t_k, t_k+1). A `HumanOverlay` is, for human ``human`` (its row in
``observation["humans"]``): an optional text label drawn beside it (e.g. ``"0.42"``), an
optional ``value`` in [0, 1] drawn as a halo on the floor whose opacity is the value, an
optional colour (default: the human's), and an optional grid image laid on the floor (a heat
map of values in [0, 1] drawn in ``grid_color`` with opacity ``value * grid_alpha``, or an RGBA
image), placed by ``grid_extent`` in metres relative to the human (``grid_frame="human"``) or in
world coordinates (``"world"``). `overlays_from_values` builds labels and halos from a vector of
per-human values (attention weights). An ``overlay`` callable given to `record_episode`
(``overlay(policy, env)``) takes precedence over the policy's method.

Command line (`add_render_parser` registers it on ``scr-mj``)::

    scr-mj render --policy orca --task circle_crossing --phase test --case 0 \
        --out videos/orca.mp4 [--gif] [--camera top|perspective] [--size 480] [--fps 20] \
        [--dynamics dynamic|kinematic] [--snapshots 6,9.2] [--msaa 4]
    scr-mj render --policies orca,linear --case 0 --out videos/orca_vs_linear.mp4

``--policies`` renders several policies' episodes of the same case side by side (each NAME or
NAME=WEIGHTS); ``--gif`` also writes FILE.gif (320 px, 10 fps), an ``.gif`` out path writes
only the GIF; ``--snapshots`` writes PNG stills FILE_t6.0.png with the whole trajectories so
far (a time after the end of the longest episode is an error, raised before anything is
written). Bad input raises ValueError naming it, before any work.

Speed (2-core CPU machine shared with another job, Mesa llvmpipe through EGL, 480 x 480, all
decorations and per-human overlays with heat maps): ~57-60 frames/s rendering, ~48-51 with
H.264 encoding (`benchmarks/render_speed.py`); ``msaa=4`` costs ~1.7x.

Public API: `HumanOverlay`, `FrameOverlay`, `overlays_from_values`, `Recording`,
`record_episode`, `RenderOptions`, `FrameRenderer` (``render_frame``, ``render_state``,
``render_env``, ``project``), `project_points`, `frame_times`, `frame_count`, `iter_frames`,
`write_video`, `write_gif`, `write_snapshots`, `ensure_gl_backend`, `add_render_parser`.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import io
import math
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np

from scr_mj import arena

CAMERAS = ("top", "perspective")
#: Outcome banner colours (RGB 0-255).
BANNER_COLORS = {"success": (30, 140, 60), "collision": (200, 30, 30), "timeout": (200, 130, 0)}
MIN_SIZE, MAX_SIZE = 64, 2048
_GOAL_STAR_COLOR = np.array([0.85, 0.1, 0.1, 1.0], np.float32)
_DEFAULT_GRID_COLOR = (0.1, 0.3, 0.95)


# --------------------------------------------------------------------------------------------
# GL backend
# --------------------------------------------------------------------------------------------
_GL_PROBE = (
    "import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); "
    "m = mujoco.MjModel.from_xml_string('<mujoco/>'); "
    "mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100); print('ok')"
)


def _gl_works(backend: str) -> bool:
    """Whether MuJoCo can make an offscreen context with `backend`, tried in a subprocess."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env["MUJOCO_GL"] = backend
    try:
        result = subprocess.run([sys.executable, "-c", _GL_PROBE], env=env, capture_output=True,
                                text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return result.returncode == 0 and "ok" in result.stdout


def ensure_gl_backend(verbose: bool = True) -> str:
    """Makes sure MuJoCo will get a working offscreen GL backend; returns its name.

    With no display and ``MUJOCO_GL`` unset, `scr_mj` selects ``egl`` before mujoco is imported.
    If mujoco is not imported yet and ``MUJOCO_GL`` is ``egl`` with no display, this probes EGL
    in a subprocess (~0.5 s) and, if it fails, switches to ``osmesa`` (saying so on stderr).
    Once mujoco is imported the backend is fixed; this then only reports it.

    Raises:
        RuntimeError: if neither EGL nor OSMesa works.
    """
    backend = os.environ.get("MUJOCO_GL", "").lower()
    if "mujoco" in sys.modules or backend != "egl" or os.environ.get("DISPLAY"):
        return backend or "default"
    if _gl_works("egl"):
        return "egl"
    if _gl_works("osmesa"):
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ["PYOPENGL_PLATFORM"] = "osmesa"
        if verbose:
            print("scr_mj.rendering: EGL failed here; falling back to MUJOCO_GL=osmesa",
                  file=sys.stderr)
        return "osmesa"
    raise RuntimeError("no offscreen OpenGL: MUJOCO_GL=egl and MUJOCO_GL=osmesa both fail "
                       "(install Mesa's libEGL or libOSMesa, or set DISPLAY)")


# --------------------------------------------------------------------------------------------
# Overlay protocol
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class HumanOverlay:
    """What a policy shows about one human (see the module docstring for the protocol).

    Attributes:
        human: the human's index (its row in ``observation["humans"]``, 0-based).
        text: a short label drawn beside the human (e.g. an attention weight ``"0.42"``).
        value: optional number in [0, 1]: a halo on the floor around the human with this
            opacity (e.g. the attention weight); also scales a scalar grid's opacity.
        color: RGB or RGBA in [0, 1] of the text and halo; default the human's colour.
        grid: optional map laid on the floor: (rows, cols) values in [0, 1] drawn in
            `grid_color`, or (rows, cols, 4) RGBA in [0, 1]. Row 0 is at the lowest y, column
            0 at the lowest x (``imshow(origin="lower")``).
        grid_extent: (xmin, xmax, ymin, ymax) of the grid in metres; required with `grid`.
        grid_frame: ``"human"``: extent relative to the human's position in each frame (local
            occupancy/empowerment maps); ``"world"``: world coordinates.
        grid_color: RGB in [0, 1] of a scalar grid (default blue, the paper's "blue maps").
        grid_alpha: opacity of a scalar grid's value 1.
    """

    human: int
    text: str | None = None
    value: float | None = None
    color: tuple | None = None
    grid: np.ndarray | None = None
    grid_extent: tuple | None = None
    grid_frame: str = "human"
    grid_color: tuple = _DEFAULT_GRID_COLOR
    grid_alpha: float = 0.6

    def __post_init__(self):
        if not isinstance(self.human, (int, np.integer)) or self.human < 0:
            raise ValueError(f"HumanOverlay.human must be an int >= 0, got {self.human!r}")
        if self.value is not None and not np.isfinite(self.value):
            raise ValueError(f"HumanOverlay.value must be finite, got {self.value!r}")
        if self.color is not None and len(self.color) not in (3, 4):
            raise ValueError(f"HumanOverlay.color must be RGB or RGBA, got {self.color!r}")
        if self.grid is not None:
            grid = np.asarray(self.grid, dtype=float)
            if not (grid.ndim == 2 or (grid.ndim == 3 and grid.shape[2] == 4)) or 0 in grid.shape:
                raise ValueError(f"HumanOverlay.grid must be (rows, cols) or (rows, cols, 4), "
                                 f"got shape {grid.shape}")
            if self.grid_extent is None or len(self.grid_extent) != 4:
                raise ValueError("HumanOverlay.grid needs grid_extent (xmin, xmax, ymin, ymax)")
            x0, x1, y0, y1 = (float(v) for v in self.grid_extent)
            if not (x1 > x0 and y1 > y0):
                raise ValueError(f"HumanOverlay.grid_extent must have xmax > xmin and "
                                 f"ymax > ymin, got {self.grid_extent!r}")
            if self.grid_frame not in ("human", "world"):
                raise ValueError(f"HumanOverlay.grid_frame must be 'human' or 'world', "
                                 f"got {self.grid_frame!r}")


@dataclasses.dataclass(frozen=True)
class FrameOverlay:
    """A policy's overlay of one decision: per-human overlays and an optional caption line
    (e.g. ``"V(s) = 0.53"``) drawn under the time line."""

    humans: tuple[HumanOverlay, ...] = ()
    caption: str | None = None

    @classmethod
    def coerce(cls, value) -> FrameOverlay | None:
        """A `FrameOverlay` from what ``overlay(env)`` returned (None, a FrameOverlay, or a
        sequence of HumanOverlay)."""
        if value is None or isinstance(value, FrameOverlay):
            return value
        items = tuple(value)
        for item in items:
            if not isinstance(item, HumanOverlay):
                raise ValueError(f"an overlay must be a FrameOverlay or a sequence of "
                                 f"HumanOverlay, got an item {item!r}")
        return cls(humans=items)


def overlays_from_values(values, mask=None, fmt: str = "{:.2f}", color=None,
                         halo: bool = True) -> list[HumanOverlay]:
    """Per-human labels (and halos) from one value per human, e.g. SARL's attention weights.

    Args:
        values: (H,) numbers; humans masked out (or NaN) get no overlay.
        mask: optional (H,) bool, which humans are in the scene.
        fmt: format of the label.
        color: colour of labels and halos (default each human's).
        halo: also draw a halo with opacity ``value / max(values)``.
    """
    values = np.asarray(values, dtype=float).reshape(-1)
    keep = np.isfinite(values) if mask is None else (np.asarray(mask, bool) & np.isfinite(values))
    top = float(np.max(np.abs(values[keep]))) if keep.any() else 1.0
    top = top if top > 0 else 1.0
    return [
        HumanOverlay(human=int(i), text=fmt.format(values[i]), color=color,
                     value=float(np.clip(values[i] / top, 0.0, 1.0)) if halo else None)
        for i in np.flatnonzero(keep)
    ]


# --------------------------------------------------------------------------------------------
# Recording
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Recording:
    """One episode's motion, enough to render it (pure data: no simulator needed).

    Attributes:
        policy: name shown in the frame.
        control_timestep: seconds per control step.
        substeps: physics substeps per control step.
        path: (steps * substeps + 1, 1 + H, 2) agent positions at the start and after every
            physics substep, robot row 0 (parked absent humans included).
        radii: (1 + H,) disc radii.
        goals: (1 + H, 2) goals, robot first.
        human_mask: (H,) humans in the scene.
        events: per control step, the task's event.
        outcome: ``"success"``, ``"collision"`` or ``"timeout"``.
        overlays: per control step, the `FrameOverlay` of the decision taken at its start
            (or None).
        task, case: where it came from (informative).
        obstacles: (M, 3) the model's pillars (x, y, radius; parked ones included) in this
            episode; None: as the renderer's model has them.
    """

    policy: str
    control_timestep: float
    substeps: int
    path: np.ndarray
    radii: np.ndarray
    goals: np.ndarray
    human_mask: np.ndarray
    events: list
    outcome: str
    overlays: list
    task: str | None = None
    case: int | None = None
    obstacles: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return len(self.events)

    @property
    def duration(self) -> float:
        """Episode length in seconds."""
        return self.steps * self.control_timestep

    @property
    def substep_dt(self) -> float:
        return self.control_timestep / self.substeps

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(1 + H, 2) positions and velocities at time `t` (clamped to [0, duration]),
        interpolated linearly between the recorded substep states; the velocity is that of
        the substep segment holding `t`."""
        path = self.path
        segments = len(path) - 1
        if segments == 0:
            return path[0].copy(), np.zeros_like(path[0])
        u = min(max(t, 0.0), self.duration) / self.substep_dt
        i = min(int(math.floor(u + 1e-9)), segments - 1)
        w = min(max(u - i, 0.0), 1.0)
        delta = path[i + 1] - path[i]
        return path[i] + w * delta, delta / self.substep_dt

    def history(self, t: float, since: float = 0.0,
                spacing: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
        """Past positions for trails: times (K,) on a fixed grid of `spacing` s within
        [since, t) (stable from frame to frame) then `t`, and the positions (K, 1 + H, 2)."""
        t = min(max(t, 0.0), self.duration)
        first = max(0.0, math.ceil((since - 1e-9) / spacing) * spacing)
        times = np.append(np.arange(first, t - 1e-9, spacing), t)
        if len(self.path) == 1:
            return times, np.repeat(self.path[:1], len(times), axis=0)
        j = times / self.substep_dt
        i = np.minimum(np.floor(j + 1e-9).astype(int), len(self.path) - 2)
        w = np.clip(j - i, 0.0, 1.0)[:, None, None]
        return times, self.path[i] * (1 - w) + self.path[i + 1] * w

    def overlay_at(self, t: float) -> FrameOverlay | None:
        """The overlay shown at time `t`: that of the decision taken at the start of the
        control step holding `t` (the last step's at the end)."""
        if not self.overlays:
            return None
        k = min(max(int(math.floor(t / self.control_timestep + 1e-9)), 0), len(self.overlays) - 1)
        return self.overlays[k]


class _Capture:
    """The ``on_step(env, timestep)`` hook of `scr_mj.evaluation.runner.run_episode`."""

    def __init__(self, policy, overlay):
        self.policy = policy
        self.overlay = overlay
        self.path, self.events, self.overlays = [], [], []

    def __call__(self, env, timestep):
        physics, task = env.physics, env.task
        if timestep.first():
            self.path = [physics.agent_positions()[None]]
            self.events, self.overlays = [], []
            self.radii = np.array(physics.agent_radii(), dtype=float)
            self.goals = np.concatenate([task.robot_goal[None], task.human_goals])
            self.human_mask = np.array(task.human_mask, dtype=bool)
            self.control_timestep = float(env.control_timestep())
            return
        substeps = physics.substep_positions()
        self.path.append(substeps[1:])
        self.substeps = len(substeps) - 1
        self.events.append(task.last_step.event)
        if self.overlay is not None:
            value = self.overlay(self.policy, env)
        else:
            method = getattr(self.policy, "overlay", None)
            value = method(env) if callable(method) else None
        self.overlays.append(FrameOverlay.coerce(value))


def record_episode(env, policy, case: int | None = None, overlay: Callable | None = None,
                   task_name: str | None = None, name: str | None = None) -> Recording:
    """Plays one episode (`scr_mj.evaluation.runner.run_episode`, no human-time continuation)
    and records it for rendering.

    Args:
        env: the task's environment.
        policy: a `scr_mj.policies.Policy`; its ``overlay(env)`` is recorded if it has one.
        case: case of the task's phase (default: the task's next case).
        overlay: optional ``overlay(policy, env)`` used instead of the policy's method.
        task_name, name: labels stored in the recording (name defaults to ``policy.name``).
    """
    from scr_mj.evaluation.runner import run_episode

    capture = _Capture(policy, overlay)
    record = run_episode(env, policy, case, human_time=False, on_step=capture)
    substeps = getattr(capture, "substeps", None) or max(
        1, round(env.control_timestep() / env.physics.model.opt.timestep))
    return Recording(
        policy=name or getattr(policy, "name", type(policy).__name__),
        control_timestep=capture.control_timestep, substeps=int(substeps),
        path=np.concatenate(capture.path), radii=capture.radii, goals=capture.goals,
        human_mask=capture.human_mask, events=capture.events, outcome=record.outcome,
        overlays=capture.overlays, task=task_name, case=env.task.case,
        obstacles=env.physics.obstacles(),
    )


# --------------------------------------------------------------------------------------------
# Camera projection
# --------------------------------------------------------------------------------------------
class _Projector:
    """World points to pixels through an `mjvGLCamera`, as ``mjr_render`` sets up its
    projection (u right, v down, (0, 0) the top-left corner of the image)."""

    def __init__(self, cam, width: int, height: int):
        forward = np.array(cam.forward, dtype=float)
        up = np.array(cam.up, dtype=float)
        self.basis = np.stack([np.cross(forward, up), up, forward], axis=1)  # right, up, fwd
        self.origin = np.array(cam.pos, dtype=float)
        bottom, top = float(cam.frustum_bottom), float(cam.frustum_top)
        halfwidth = float(cam.frustum_width) or 0.5 * width / height * (top - bottom)
        self.orthographic = bool(cam.orthographic)
        self.near = float(cam.frustum_near)
        # ndc = (camera-plane coordinate - centre) / half extent; pixel = (ndc + 1) / 2 * size
        self.scale = np.array([0.5 * width / halfwidth, -0.5 * height / (0.5 * (top - bottom))])
        self.offset = np.array([0.5 * width - float(cam.frustum_center) * self.scale[0],
                                0.5 * height - 0.5 * (top + bottom) * self.scale[1]])

    def __call__(self, points) -> np.ndarray:
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        c = (points - self.origin) @ self.basis
        xy = c[:, :2]
        if not self.orthographic:
            with np.errstate(divide="ignore", invalid="ignore"):
                xy = self.near * xy / c[:, 2:3]
        return xy * self.scale + self.offset


def _project_gl_camera(cam, points, width: int, height: int) -> np.ndarray:
    """World points (N, 3) to pixels (N, 2) through an `mjvGLCamera` (see `_Projector`)."""
    return _Projector(cam, width, height)(points)


def _mono_camera(scene):
    import mujoco

    return mujoco.mjv_averageCamera(scene.camera[0], scene.camera[1])


def project_points(model, data, camera: str, points, width: int, height: int) -> np.ndarray:
    """Projects world points (N, 3) to pixel coordinates (N, 2) (u to the right, v down,
    (0, 0) the image's top-left corner; pixel (row, col) = (floor(v), floor(u))) for the named
    model camera (orthographic ``top`` or ``perspective``) in a `width` x `height` image.

    Args:
        model, data: a `mujoco.MjModel` / `MjData` (or dm_control wrappers) whose camera pose
            is current (after ``mj_kinematics`` + ``mj_camlight`` or a step).

    Raises:
        ValueError: on an unknown camera name.
    """
    import mujoco

    model = getattr(model, "ptr", model)
    data = getattr(data, "ptr", data)
    cam_id = _camera_id(model, camera)
    scene = mujoco.MjvScene(model, maxgeom=1)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
    cam.fixedcamid = cam_id
    mujoco.mjv_updateCamera(model, data, cam, scene)
    return _project_gl_camera(_mono_camera(scene), points, width, height)


def _camera_id(model, camera: str) -> int:
    import mujoco

    cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, str(camera))
    if cam_id < 0:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i)
                 for i in range(model.ncam)]
        raise ValueError(f"unknown camera {camera!r}; available: {', '.join(names)}")
    return cam_id


# --------------------------------------------------------------------------------------------
# Frame renderer
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class RenderOptions:
    """What frames show.

    Attributes:
        trail: seconds of fading trail behind each agent (0: none; ``inf``: the whole past,
            not faded, as in snapshots).
        trail_spacing: seconds between trail points.
        arrows: velocity arrows for ``"all"`` agents, the ``"robot"`` only, or ``"none"``.
        numbers: human numbers.
        goals: the robot's goal star (the goal sites of the model are always drawn).
        overlays: the policy's overlays.
        text: time line, title and caption.
        banner: the outcome banner once the episode is over.
        msaa: multisampling of the offscreen buffer: 0 (the default) is ~1.7x faster in
            software GL; 4 smooths edges. GIFs are downscaled with a Lanczos filter, which
            smooths them anyway.
    """

    trail: float = 3.0
    trail_spacing: float = 0.1
    arrows: str = "all"
    numbers: bool = True
    goals: bool = True
    overlays: bool = True
    text: bool = True
    banner: bool = True
    msaa: int = 0

    def __post_init__(self):
        if not (self.trail >= 0):
            raise ValueError(f"trail must be >= 0 seconds, got {self.trail!r}")
        if not (self.trail_spacing > 0):
            raise ValueError(f"trail_spacing must be > 0, got {self.trail_spacing!r}")
        if self.arrows not in ("all", "robot", "none"):
            raise ValueError(f"arrows must be 'all', 'robot' or 'none', got {self.arrows!r}")

    @classmethod
    def bare(cls, **changes) -> RenderOptions:
        """Only the model's own geometry (no trails, arrows, stars, text): for tests."""
        return cls(**{**dict(trail=0.0, arrows="none", numbers=False, goals=False,
                             overlays=False, text=False, banner=False), **changes})


_FONT_PATHS = ("/usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf",
               "/usr/share/fonts/TTF/DejaVuSans-Bold.ttf")
_FONT_CACHE: dict = {}


def _font(size: float):
    from PIL import ImageFont

    size = max(int(round(size)), 6)
    if size not in _FONT_CACHE:
        path = next((p for p in _FONT_PATHS if os.path.exists(p)), None)
        _FONT_CACHE[size] = (ImageFont.truetype(path, size) if path
                             else ImageFont.load_default(size=size))
    return _FONT_CACHE[size]


class _Sprites:
    """Text rendered once by PIL and alpha-blended into frames with numpy (cached by text,
    size, colours and anchor): drawing text costs ~20 us a label instead of ~200 us."""

    def __init__(self, capacity: int = 4096):
        self.capacity = capacity
        self.cache: dict = {}

    def get(self, text, size, fill, stroke, stroke_fill, anchor):
        key = (text, size, fill, stroke, stroke_fill, anchor)
        sprite = self.cache.get(key)
        if sprite is None:
            from PIL import Image, ImageDraw

            font = _font(size)
            x0, y0, x1, y1 = font.getbbox(text, anchor=anchor, stroke_width=stroke)
            w, h = max(x1 - x0, 1), max(y1 - y0, 1)
            image = Image.new("RGBA", (w, h), (0, 0, 0, 0))
            ImageDraw.Draw(image).text((-x0, -y0), text, font=font, fill=fill, anchor=anchor,
                                       stroke_width=stroke, stroke_fill=stroke_fill)
            rgba = np.asarray(image, dtype=np.float32) / 255.0
            sprite = (int(x0), int(y0), rgba[..., :3] * rgba[..., 3:], rgba[..., 3:])
            if len(self.cache) >= self.capacity:
                self.cache.clear()
            self.cache[key] = sprite
        return sprite

    def draw(self, frame, xy, text, size, fill=(20, 20, 20, 255), stroke=1,
             stroke_fill=(255, 255, 255, 255), anchor="la"):
        x0, y0, premul, alpha = self.get(text, size, fill, stroke, stroke_fill, anchor)
        _blend(frame, int(round(xy[0])) + x0, int(round(xy[1])) + y0, premul, alpha)


def _blend(frame, x, y, premul, alpha) -> None:
    """Blends a premultiplied RGB (h, w, 3) / alpha (h, w, 1) float image into `frame` (uint8)
    with its top-left corner at (x, y), clipped to the frame."""
    h, w = alpha.shape[:2]
    H, W = frame.shape[:2]
    fx0, fy0, fx1, fy1 = max(x, 0), max(y, 0), min(x + w, W), min(y + h, H)
    if fx0 >= fx1 or fy0 >= fy1:
        return
    sx0, sy0 = fx0 - x, fy0 - y
    sx1, sy1 = sx0 + fx1 - fx0, sy0 + fy1 - fy0
    region = frame[fy0:fy1, fx0:fx1]
    a = alpha[sy0:sy1, sx0:sx1]
    # premul <= alpha, so the result stays within [0, 255]
    out = region * (1.0 - a) + premul[sy0:sy1, sx0:sx1] * 255.0 + 0.5
    region[...] = out.astype(np.uint8)


def _perspective_coefficients(screen, source) -> tuple:
    """PIL PERSPECTIVE coefficients mapping output pixels `screen` (4, 2) to input `source`."""
    rows, rhs = [], []
    for (x, y), (sx, sy) in zip(screen, source, strict=True):
        rows.append([x, y, 1, 0, 0, 0, -x * sx, -y * sx])
        rhs.append(sx)
        rows.append([0, 0, 0, x, y, 1, -x * sy, -y * sy])
        rhs.append(sy)
    return tuple(np.linalg.solve(np.array(rows, float), np.array(rhs, float)))


def _star_triangles(center, outer: float, inner: float, z: float):
    """(10, 3, 3): the ten triangles (centre, rim k, rim k+1) of a five-pointed star on the
    plane z."""
    angles = np.pi / 2 + np.arange(10) * np.pi / 5
    radii = np.where(np.arange(10) % 2 == 0, outer, inner)
    rim = np.stack([center[0] + radii * np.cos(angles), center[1] + radii * np.sin(angles),
                    np.full(10, z)], axis=1)
    c = np.array([center[0], center[1], z])
    return np.stack([np.broadcast_to(c, (10, 3)), rim, np.roll(rim, -1, axis=0)], axis=1)


def _gl_context_class():
    """MuJoCo's GL context class, or a headless one (EGL, else OSMesa) when mujoco picked GLFW
    with no display (mujoco imported before scr_mj, with ``MUJOCO_GL`` unset)."""
    import mujoco

    cls = getattr(mujoco, "GLContext", None)
    headless = sys.platform.startswith("linux") and not os.environ.get("DISPLAY")
    if headless and (cls is None or "glfw" in getattr(cls, "__module__", "")):
        platform = os.environ.get("PYOPENGL_PLATFORM", "").lower()
        for name in ("egl", "osmesa"):
            if platform and platform != name:
                continue
            try:
                module = importlib.import_module(f"mujoco.{name}")
                return module.GLContext
            except Exception:  # noqa: BLE001 - try the next backend
                continue
    return cls


class _Canvas:
    """An offscreen GL context, MuJoCo's render context and a scene, for one frame size."""

    def __init__(self, model, width: int, height: int, max_geom: int):
        import mujoco

        cls = _gl_context_class()
        self.gl = self.con = None
        try:
            if cls is not None:
                self.gl = cls(width, height)
                self.gl.make_current()
            self.con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        except Exception as error:  # noqa: BLE001 - re-raised with the likely fix
            backend = os.environ.get("MUJOCO_GL", "unset")
            raise RuntimeError(
                f"cannot create an offscreen OpenGL context (MUJOCO_GL={backend}, "
                f"context {getattr(cls, '__module__', cls)}): {error}. Headless machines need "
                f"Mesa's libEGL (MUJOCO_GL=egl) or libOSMesa (MUJOCO_GL=osmesa), set before "
                f"mujoco is imported") from error
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.con)
        self.scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self.rect = mujoco.MjrRect(0, 0, width, height)
        self._buffer = np.empty((height, width, 3), np.uint8)
        self._mj = mujoco

    def render(self) -> np.ndarray:
        """Renders the scene; returns a new (height, width, 3) uint8 image, row 0 on top."""
        if self.gl is not None:
            self.gl.make_current()
        self._mj.mjr_render(self.rect, self.scene, self.con)
        self._mj.mjr_readPixels(self._buffer, None, self.rect, self.con)
        return self._buffer[::-1].copy()

    def close(self) -> None:
        """Frees the render context, then the GL context (in that order)."""
        if self.con is None:
            return
        if self.gl is not None:
            self.gl.make_current()
        self.con.free()
        self.con = None
        if self.gl is not None:
            self.gl.free()
            self.gl = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown: nothing left to free
            pass


def _simplify_indices_py(points, tolerance, max_span):
    """Greedy polyline simplification (see `_simplify`); max_span <= 0: unlimited."""
    k_num = points.shape[0]
    keep = np.empty(k_num, np.int64)
    keep[0] = 0
    n = 1
    i = 0
    while i < k_num - 1:
        j = i + 1
        while j + 1 < k_num and (max_span <= 0 or j + 1 - i <= max_span):
            cx = points[j + 1, 0] - points[i, 0]
            cy = points[j + 1, 1] - points[i, 1]
            length = math.sqrt(cx * cx + cy * cy)
            ok = True
            for m in range(i + 1, j + 1):
                dx = points[m, 0] - points[i, 0]
                dy = points[m, 1] - points[i, 1]
                if length > 1e-9:
                    off = abs(dx * cy - dy * cx) / length
                else:
                    off = math.sqrt(dx * dx + dy * dy)
                if off > tolerance:
                    ok = False
                    break
            if not ok:
                break
            j += 1
        keep[n] = j
        n += 1
        i = j
    return keep[:n]


def _simplify(points, tolerance: float, max_span: int | None = None) -> list[int]:
    """Indices of a greedy simplification of a polyline (K, 2): every dropped point lies
    within `tolerance` of its chord, and chords span at most `max_span` input segments."""
    global _simplify_indices
    if _simplify_indices is None:  # numba is imported (and the kernel loaded) on first use
        import numba

        _simplify_indices = numba.njit(cache=True)(_simplify_indices_py)
    points = np.ascontiguousarray(points, dtype=np.float64)
    return _simplify_indices(points, float(tolerance), int(max_span or 0)).tolist()


_simplify_indices = None


#: Colour trails fade into (the floor checker's mean grey).
_TRAIL_FLOOR = np.array([0.89, 0.89, 0.89])
_ZERO3 = np.zeros(3)
_EYE9 = np.eye(3).reshape(9)
#: The floor of the render-only model: a big box (a plane costs ~3x more to fill in software
#: GL, and the big size fills the perspective camera's view up to its horizon).
_RENDER_FLOOR_HALF_SIZE = 40.0


class FrameRenderer:
    """Renders crowd frames from a render-only copy of a crowd arena model.

    Args:
        model: the task's model (``env.physics.model``, a `mujoco.MjModel` or its dm_control
            wrapper); it is copied, so the simulation is never touched.
        size: frame width and height in pixels (even, 64-2048).
        camera: ``"top"`` (orthographic, +-6 m) or ``"perspective"`` (any camera of the model).
        options: a `RenderOptions`.

    The copy is tuned for software GL (Mesa llvmpipe) and for video: no shadows, reflections,
    skybox, fog or haze; coarser built-in meshes (24 slices, 4 stacks); lights scaled so an
    upward face is lit ~1.1x (the arena's ~1.7x washes out the agents' colours from above)
    with little specular; a 0.3-300 m depth range; and a floor that is a large box with the
    arena's checker material instead of a plane (same look, ~3x cheaper to fill, and no black
    band beyond the 24 m arena in perspective).

    Raises:
        ValueError: on a bad size or an unknown camera.
    """

    def __init__(self, model, size: int = 480, camera: str = "top",
                 options: RenderOptions = RenderOptions()):
        import mujoco

        _check_size(size)
        source = getattr(model, "ptr", model)
        self._cam_id = _camera_id(source, camera)
        self.camera = camera
        self.size = int(size)
        self.options = options
        m = self.model = copy.deepcopy(source)
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, self.size)
        m.vis.global_.offheight = max(m.vis.global_.offheight, self.size)
        m.vis.quality.offsamples = int(options.msaa)
        m.vis.quality.shadowsize = 0
        # Coarser built-in meshes: discs stay round at video sizes, arrows and capsules cost
        # ~4x fewer triangles (software GL is vertex-bound for these).
        m.vis.quality.numslices = min(int(m.vis.quality.numslices), 24)
        m.vis.quality.numstacks = min(int(m.vis.quality.numstacks), 4)
        m.light_castshadow[:] = 0
        # The arena's lights add up to ~1.7x on an upward face: fine for the textured floor
        # (GL caps lit texels at 1) but it washes out the agents' colours seen from above.
        # Scale the diffuse terms so that an upward face gets ~1.1x, and drop specular.
        head = m.vis.headlight
        diffuse = float(head.diffuse[0]) + float(m.light_diffuse[:, 0].sum())
        budget = 1.1 - float(head.ambient[0]) - float(m.light_ambient[:, 0].sum())
        if diffuse > budget > 0:
            head.diffuse[:] = np.asarray(head.diffuse) * budget / diffuse
            m.light_diffuse[:] *= budget / diffuse
        m.light_specular[:] = np.minimum(m.light_specular, 0.05)
        head.specular[:] = np.minimum(np.asarray(head.specular), 0.05)
        # Depth range 0.3-300 m: with the model's small extent (~3 m) the near plane sits at
        # 3 cm, and the floor decals (trails, goals) z-fight 12 m away in perspective.
        extent = float(m.stat.extent) or 1.0
        m.vis.map.znear = 0.3 / extent
        m.vis.map.zfar = 300.0 / extent
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        if floor >= 0 and m.geom_type[floor] == mujoco.mjtGeom.mjGEOM_PLANE:
            old = float(m.geom_size[floor, 0]) or 12.0
            m.geom_type[floor] = mujoco.mjtGeom.mjGEOM_BOX
            m.geom_size[floor] = [_RENDER_FLOOR_HALF_SIZE, _RENDER_FLOOR_HALF_SIZE, 0.01]
            m.geom_pos[floor, 2] -= 0.01
            material = m.geom_matid[floor]
            if material >= 0:
                m.mat_texrepeat[material] *= _RENDER_FLOOR_HALF_SIZE / old
        self.data = mujoco.MjData(m)
        mujoco.mj_kinematics(m, self.data)
        mujoco.mj_camlight(m, self.data)  # camera poses: `project` works before any frame
        self._layout = arena.agent_elements(m)
        self._canvas = _Canvas(m, self.size, self.size, max_geom=4000)
        flags = self._canvas.scene.flags
        for flag in ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX", "mjRND_FOG",
                     "mjRND_HAZE"):
            flags[getattr(mujoco.mjtRndFlag, flag)] = 0
        self._vopt = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = self._cam_id
        self._mj = mujoco
        self._sprites = _Sprites()
        self._grid_cache: dict = {}
        geoms = self._layout["geoms"]
        self.colors = m.geom_rgba[geoms].copy()  # (1 + H, 4)
        self._arrow_colors = np.concatenate([self.colors[:, :3] * 0.55,
                                             np.ones((len(geoms), 1))], axis=1).astype(np.float32)
        self.heights = 2 * (m.geom_size[geoms, 1] + m.geom_size[geoms, 0])
        self._scene_key = None
        self._star = None

    # -- lifecycle ----------------------------------------------------------------------------
    def close(self) -> None:
        if self._canvas is not None:
            self._canvas.close()
            self._canvas = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def num_humans(self) -> int:
        return len(self._layout["geoms"]) - 1

    # -- state --------------------------------------------------------------------------------
    def _set_scene(self, radii, goals, obstacles=None) -> None:
        radii = np.asarray(radii, float)
        goals = np.asarray(goals, float)
        key = (radii.tobytes(), goals.tobytes(),
               None if obstacles is None else np.asarray(obstacles, float).tobytes())
        if key == self._scene_key:
            return
        m, layout = self.model, self._layout
        if obstacles is not None:
            arena.place_obstacles(m, layout["obstacle_bodies"], layout["obstacle_geoms"],
                                  obstacles)
        geoms = layout["geoms"]
        m.geom_size[geoms, 0] = radii
        m.geom_rbound[geoms] = radii + m.geom_size[geoms, 1]
        m.site_pos[layout["sites"], :2] = goals
        self.heights = 2 * (m.geom_size[geoms, 1] + m.geom_size[geoms, 0])
        self._scene_key = key
        self._star = None

    def _set_positions(self, positions) -> None:
        d = self.data
        d.qpos[self._layout["qpos"]] = np.asarray(positions, float).reshape(-1)
        self._mj.mj_kinematics(self.model, d)
        self._mj.mj_camlight(self.model, d)

    def project(self, points) -> np.ndarray:
        """World points (N, 3) to pixels (N, 2) of this renderer's camera and size (u right, v
        down; pixel (row, col) = (floor(v), floor(u)))."""
        return project_points(self.model, self.data, self.camera, points, self.size, self.size)

    # -- 3-D decorations (scene geoms: correctly occluded in both cameras) ---------------------
    def _geom(self, scene, type_, size, pos, mat, rgba):
        n = scene.ngeom
        if n >= scene.maxgeom:
            return None
        g = scene.geoms[n]
        self._mj.mjv_initGeom(g, type_, size, pos, mat, rgba)
        g.category = 4  # mjCAT_DECOR
        scene.ngeom = n + 1
        return g

    def _connector(self, scene, type_, width, a, b, rgba):
        g = self._geom(scene, type_, _ZERO3, _ZERO3, _EYE9, rgba)
        if g is not None:
            self._mj.mjv_connector(g, type_, width, a, b)

    def _decorate(self, scene, positions, velocities, mask, goals, history, trail_age,
                  trail_length):
        mj = self._mj
        opt = self.options
        active = np.flatnonzero(np.concatenate([[True], mask]))
        line = mj.mjtGeom.mjGEOM_LINE
        if history is not None and len(history) > 1:
            # Opaque lines fading into the floor colour (transparent geoms cost ~2x), along a
            # simplified polyline: ~25 us of software GL per line, so a straight walk is a few
            # lines, a curve as many as it needs to stay within a pixel.
            width = max(2.0, self.size / 120)
            ages = None if trail_age is None else np.append(np.asarray(trail_age, float), 0.0)
            tolerance = 12.0 / self.size  # ~1 pixel of the top camera, in metres
            max_span = None if ages is None else max(2, int(round(0.5 / opt.trail_spacing)))
            if ages is not None and not trail_length > 0:
                ages = None
            for a in active:
                pts = history[:, a]
                keep = _simplify(pts, tolerance, max_span)
                color = self.colors[a, :3] * 0.9
                for i, j in zip(keep[:-1], keep[1:], strict=True):
                    if ages is None:
                        mix = 1.0
                    else:
                        mix = 1.0 - 0.5 * (ages[i] + ages[j]) / trail_length
                        if mix < 0.05:
                            continue
                    rgba = np.empty(4, np.float32)
                    rgba[:3] = _TRAIL_FLOOR + (color - _TRAIL_FLOOR) * mix
                    rgba[3] = 1.0
                    self._connector(scene, line, width, np.array([*pts[i], 0.02]),
                                    np.array([*pts[j], 0.02]), rgba)
        if opt.goals:
            if self._star is None:
                star = []
                for v0, v1, v2 in _star_triangles(goals[0], 0.32, 0.13, 0.012):
                    e1, e2 = v1 - v0, v2 - v0
                    l1, l2 = np.linalg.norm(e1), np.linalg.norm(e2)
                    mat = np.column_stack([e1 / l1, e2 / l2, [0, 0, 1]]).reshape(9)
                    star.append((np.array([l1, l2, 0.0]), v0.copy(), mat))
                self._star = star
            triangle = mj.mjtGeom.mjGEOM_TRIANGLE
            for size, pos, mat in self._star:
                self._geom(scene, triangle, size, pos, mat, _GOAL_STAR_COLOR)
        if opt.arrows != "none" and velocities is not None:
            arrow = mj.mjtGeom.mjGEOM_ARROW
            for a in (active if opt.arrows == "all" else active[:1]):
                vx, vy = velocities[a]
                if vx * vx + vy * vy < 0.0025:
                    continue
                z = float(self.heights[a]) + 0.02
                start = np.array([positions[a, 0], positions[a, 1], z])
                end = np.array([start[0] + 0.8 * vx, start[1] + 0.8 * vy, z])
                self._connector(scene, arrow, 0.05, start, end, self._arrow_colors[a])

    def _halos(self, scene, positions, radii, overlay):
        cylinder = self._mj.mjtGeom.mjGEOM_CYLINDER
        for item in overlay.humans:
            if item.value is None or item.human >= self.num_humans:
                continue
            a = item.human + 1
            alpha = float(np.clip(item.value, 0.0, 1.0)) * 0.85
            if alpha <= 0.01:
                continue
            rgb = item.color[:3] if item.color is not None else self.colors[a, :3]
            self._geom(scene, cylinder, np.array([radii[a] + 0.15, 0.002, 0.0]),
                       np.array([positions[a, 0], positions[a, 1], 0.004]), _EYE9,
                       np.array([*rgb, alpha], np.float32))

    # -- one frame ------------------------------------------------------------------------------
    def render_state(self, positions, velocities=None, *, radii=None, goals=None,
                     human_mask=None, history=None, history_age=None,
                     trail: float | None = None, overlay: FrameOverlay | None = None,
                     time: float | None = None, step: int | None = None,
                     title: str | None = None,
                     banner: str | None = None, banner_text: str | None = None) -> np.ndarray:
        """Renders one frame of the given agent state; returns (size, size, 3) uint8.

        Args:
            positions, velocities: (1 + H, 2), robot first.
            radii, goals: (1 + H,) and (1 + H, 2); default: the model's current ones.
            human_mask: (H,) humans in the scene (default all).
            history: optional (K, 1 + H, 2) past positions for trails (oldest first, the last
                one the current position); `history_age` (K - 1,) the ages in s of the points
                but the last, for fading over `trail` s (default `options.trail`; no ages: a
                solid trail).
            overlay: the policy's `FrameOverlay`.
            time, step: shown in the time line.
            title: shown top right (e.g. the policy's name).
            banner: an outcome (``success``/``collision``/``timeout``) to show its banner;
                `banner_text` its text.
        """
        opt = self.options
        positions = np.asarray(positions, float)
        mask = (np.ones(self.num_humans, bool) if human_mask is None
                else np.asarray(human_mask, bool))
        layout = self._layout
        if radii is not None or goals is not None:
            m = self.model
            self._set_scene(m.geom_size[layout["geoms"], 0] if radii is None else radii,
                            m.site_pos[layout["sites"], :2] if goals is None else goals)
        radii = self.model.geom_size[layout["geoms"], 0].copy()
        goals = self.model.site_pos[layout["sites"], :2].copy()
        self._set_positions(positions)
        canvas = self._canvas
        if canvas is None:
            raise RuntimeError("render called after close")
        scene = canvas.scene
        self._mj.mjv_updateScene(self.model, self.data, self._vopt, None, self._cam,
                                 self._mj.mjtCatBit.mjCAT_ALL, scene)
        show_overlay = overlay is not None and opt.overlays
        self._decorate(scene, positions, velocities, mask, goals, history, history_age,
                       opt.trail if trail is None else trail)
        if show_overlay:
            self._halos(scene, positions, radii, overlay)
        frame = canvas.render()
        if opt.numbers or opt.text or (banner and opt.banner) or show_overlay:
            projector = _Projector(_mono_camera(scene), self.size, self.size)
            self._draw_2d(frame, projector, positions, radii, mask,
                          overlay if show_overlay else None, time, step, title,
                          banner if opt.banner else None, banner_text)
        return frame

    def _draw_2d(self, frame, cam, positions, radii, mask, overlay, time, step, title, banner,
                 banner_text):
        opt, s, sprites = self.options, self.size, self._sprites
        if overlay is not None:
            self._draw_grids(frame, cam, positions, overlay)
        stroke = max(1, s // 240)
        active = np.flatnonzero(mask) + 1
        if (opt.numbers or overlay is not None) and len(active):
            points = np.empty((2 * len(active), 3))
            points[: len(active), :2] = positions[active]
            points[: len(active), 2] = self.heights[active] + 0.02
            points[len(active):, :2] = positions[active] + radii[active, None] * 0.75
            points[len(active):, 2] = self.heights[active]
            pixels = cam(points)
            centers, rims = pixels[: len(active)], pixels[len(active):]
            if opt.numbers:
                size = s / 34
                for a, (u, v) in zip(active, centers, strict=True):
                    sprites.draw(frame, (u, v), str(a - 1), size, stroke=stroke, anchor="mm")
            if overlay is not None:
                where = {a: i for i, a in enumerate(active)}
                size = s / 32
                for item in overlay.humans:
                    a = item.human + 1
                    if item.text is None or a not in where:
                        continue
                    rgb = item.color if item.color is not None else self.colors[a]
                    fill = tuple(int(255 * 0.7 * c) for c in rgb[:3]) + (255,)
                    u, v = rims[where[a]]
                    sprites.draw(frame, (u + 2, v - 2), item.text, size, fill=fill,
                                 stroke=max(1, s // 200), anchor="ld")
        if opt.text:
            size = s / 26
            pad = max(4, s // 80)
            if time is not None:
                line = f"t = {time:5.2f} s" + (f"   step {step}" if step is not None else "")
                sprites.draw(frame, (pad, pad), line, size, stroke=stroke)
            if title:
                sprites.draw(frame, (s - pad, pad), title, size, stroke=stroke, anchor="ra")
            if overlay is not None and overlay.caption:
                sprites.draw(frame, (pad, pad + 1.4 * size), overlay.caption, s / 32,
                             fill=(40, 40, 140, 255), stroke=stroke)
        if banner:
            color = np.array(BANNER_COLORS.get(banner, (60, 60, 60)), float)
            size = s / 18
            y0 = int(s * 0.84)
            y1 = min(s, int(y0 + 1.6 * size))
            band = frame[y0:y1]
            band[...] = (band * 0.16 + color * 0.84 + 0.5).astype(np.uint8)
            sprites.draw(frame, (s / 2, (y0 + y1) / 2), banner_text or banner.upper(), size,
                         fill=(255, 255, 255, 255), stroke=0, anchor="mm")

    def _grid_image(self, item: HumanOverlay):
        """The RGBA PIL image of an overlay's grid (cached: a decision's overlay is shown on
        several frames)."""
        from PIL import Image

        cached = self._grid_cache.get(id(item))
        if cached is not None and cached[0] is item:
            return cached[1]
        grid = np.asarray(item.grid, dtype=float)
        if grid.ndim == 2:
            rgba = np.empty(grid.shape + (4,))
            rgba[..., :3] = item.grid_color[:3]
            scale = 1.0 if item.value is None else float(np.clip(item.value, 0, 1))
            rgba[..., 3] = np.clip(grid, 0, 1) * item.grid_alpha * scale
        else:
            rgba = np.clip(grid, 0, 1)
        image = Image.fromarray((rgba * 255 + 0.5).astype(np.uint8), "RGBA")
        if len(self._grid_cache) > 256:
            self._grid_cache.clear()
        self._grid_cache[id(item)] = (item, image)
        return image

    def _draw_grids(self, frame, cam, positions, overlay):
        from PIL import Image

        s = self.size
        for item in overlay.humans:
            if item.grid is None or item.human >= self.num_humans:
                continue
            image = self._grid_image(item)
            cols, rows = image.size
            x0, x1, y0, y1 = (float(v) for v in item.grid_extent)
            if item.grid_frame == "human":
                px, py = positions[item.human + 1]
                x0, x1, y0, y1 = x0 + px, x1 + px, y0 + py, y1 + py
            world = np.array([[x0, y0, 0.003], [x1, y0, 0.003], [x1, y1, 0.003],
                              [x0, y1, 0.003]])
            screen = cam(world)
            if not np.isfinite(screen).all():
                continue
            lo = np.clip(np.floor(screen.min(axis=0)), 0, s).astype(int)
            hi = np.clip(np.ceil(screen.max(axis=0)), 0, s).astype(int)
            if (hi - lo).min() <= 0:
                continue
            # Source pixel (col j, row i) is grid[i, j]: row 0 at the lowest y.
            source = np.array([[0, 0], [cols, 0], [cols, rows], [0, rows]], float)
            coeffs = _perspective_coefficients(screen - lo, source)
            layer = image.transform((int(hi[0] - lo[0]), int(hi[1] - lo[1])),
                                    Image.PERSPECTIVE, coeffs, resample=Image.NEAREST)
            layer = np.asarray(layer, dtype=np.float32) / 255.0
            alpha = layer[..., 3:]
            _blend(frame, int(lo[0]), int(lo[1]), layer[..., :3] * alpha, alpha)

    def render_frame(self, recording: Recording, t: float, *, trail: float | None = None,
                     title: str | None = None) -> np.ndarray:
        """Renders `recording` at time `t` (clamped to its duration): interpolated state,
        trails of the last `trail` s (default `options.trail`; ``inf``: the whole past,
        unfaded), overlays, time line, and the outcome banner when `t` is at or past the end.
        """
        self._set_scene(recording.radii, recording.goals, recording.obstacles)
        tc = min(max(float(t), 0.0), recording.duration)
        positions, velocities = recording.state_at(tc)
        trail = self.options.trail if trail is None else float(trail)
        history = age = None
        if trail > 0:
            times, history = recording.history(
                tc, since=tc - trail if np.isfinite(trail) else 0.0,
                spacing=self.options.trail_spacing)
            if np.isfinite(trail):
                age = tc - times[:-1]
        ended = tc >= recording.duration - 1e-9
        step = int(math.floor(tc / recording.control_timestep + 1e-9))
        banner_text = None
        if ended:
            banner_text = {"success": f"SUCCESS in {recording.duration:.2f} s",
                           "collision": f"COLLISION at {recording.duration:.2f} s",
                           "timeout": f"TIMEOUT ({recording.duration:.0f} s)"}.get(
                recording.outcome, recording.outcome.upper())
        return self.render_state(
            positions, velocities, human_mask=recording.human_mask, history=history,
            history_age=age, trail=trail, overlay=recording.overlay_at(tc), time=tc, step=step,
            title=recording.policy if title is None else title,
            banner=recording.outcome if ended else None, banner_text=banner_text,
        )

    def render_env(self, env, title: str | None = None) -> np.ndarray:
        """Renders the environment's current state (no trails): a live view for debugging."""
        physics, task = env.physics, env.task
        goals = np.concatenate([task.robot_goal[None], task.human_goals])
        return self.render_state(
            physics.agent_positions(), physics.agent_velocities(), radii=physics.agent_radii(),
            goals=goals, human_mask=task.human_mask, time=float(physics.time()), title=title)


def _check_size(size) -> None:
    if (not isinstance(size, (int, np.integer)) or isinstance(size, bool)
            or not MIN_SIZE <= size <= MAX_SIZE or size % 2):
        raise ValueError(f"size must be an even number of pixels in [{MIN_SIZE}, {MAX_SIZE}], "
                         f"got {size!r}")


# --------------------------------------------------------------------------------------------
# Frame sequences
# --------------------------------------------------------------------------------------------
def frame_times(duration: float, fps: float) -> np.ndarray:
    """Frame times 0, 1/fps, ... with the last at exactly `duration`: ``ceil(duration * fps) +
    1`` frames."""
    n = int(math.ceil(duration * fps - 1e-9)) + 1
    times = np.arange(n) / fps
    times[-1] = duration
    return times


def frame_count(duration: float, fps: float, hold: float = 0.0) -> int:
    """Frames of a video of `duration` s: ``ceil(duration * fps) + 1 + round(hold * fps)``."""
    return len(frame_times(duration, fps)) + int(round(hold * fps))


_GAP = 4  # pixels between side-by-side panels


def iter_frames(recordings: Sequence[Recording], renderer: FrameRenderer, fps: float = 20.0,
                hold: float = 1.0, times: Iterable[float] | None = None,
                trail: float | None = None) -> Iterator[np.ndarray]:
    """Frames of one or more recordings of the same scene, side by side (left to right).

    The video lasts as long as the longest episode; a shorter one shows its last frame with
    its outcome banner meanwhile. The final frame is held `hold` s (see `frame_count`).
    `times` overrides the frame times (e.g. snapshots); `trail` the trail length.
    """
    recordings = list(recordings)
    if not recordings:
        raise ValueError("no recordings to render")
    duration = max(r.duration for r in recordings)
    if times is None:
        times = list(frame_times(duration, fps))
        held = int(round(hold * fps))
    else:
        times, held = list(times), 0
    last = None
    finished: dict = {}  # an ended episode's panel no longer changes
    for t in times:
        panels = []
        for i, r in enumerate(recordings):
            if i in finished:
                panels.append(finished[i])
                continue
            panel = renderer.render_frame(r, t, trail=trail)
            if t >= r.duration - 1e-9 and len(recordings) > 1:
                finished[i] = panel
            panels.append(panel)
        last = _side_by_side(panels)
        yield last
    for _ in range(held):
        yield last


def _side_by_side(panels: list[np.ndarray]) -> np.ndarray:
    if len(panels) == 1:
        return panels[0]
    h = panels[0].shape[0]
    gap = np.full((h, _GAP, 3), 40, np.uint8)
    parts = []
    for i, p in enumerate(panels):
        if i:
            parts.append(gap)
        parts.append(p)
    return np.concatenate(parts, axis=1)


# --------------------------------------------------------------------------------------------
# Writers (atomic: a temporary file beside the target, then a rename)
# --------------------------------------------------------------------------------------------
def _atomic_path(path: Path):
    """A temporary file beside `path` with its suffix (ffmpeg picks the format by it) and the
    usual permissions (mkstemp makes 0600)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)
    os.close(fd)
    return tmp


def _commit(tmp: str, path: Path) -> None:
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


def write_video(path, frames: Iterable[np.ndarray], fps: float = 20.0, crf: int = 23) -> int:
    """Encodes frames to an H.264 MP4 (imageio-ffmpeg's bundled ffmpeg) atomically; returns
    the number of frames. `crf`: x264 constant rate factor (lower: larger, better)."""
    import imageio.v2 as imageio

    path = Path(path)
    tmp = _atomic_path(path)
    count = 0
    try:
        writer = imageio.get_writer(
            tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=None,
            pixelformat="yuv420p", macro_block_size=2, ffmpeg_log_level="error",
            output_params=["-crf", str(int(crf)), "-preset", "veryfast", "-movflags",
                           "+faststart"],
        )
        try:
            for frame in frames:
                writer.append_data(frame)
                count += 1
        finally:
            writer.close()
        _commit(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return count


def write_gif(path, frames: Iterable[np.ndarray], fps: float = 10.0, height: int | None = 320,
              colors: int = 63) -> int:
    """Writes a small looping GIF atomically; returns the number of frames written.

    Frames are scaled to `height` pixels (Lanczos), mapped without dithering to one shared
    palette of `colors` (< 255) colours, and every frame after the first stores only the
    pixels that changed (the others transparent, disposal "keep"): ~2x smaller than whole
    frames. Decoders merge identical consecutive frames (the held end), keeping the total
    duration; decode with ``imageio.v3.imread(path, index=None, mode="RGB")``.
    """
    from PIL import Image

    from scr_mj import atomic

    if not 2 <= colors < 255:
        raise ValueError(f"colors must be in [2, 254], got {colors!r}")
    images = [_gif_image(frame, height) for frame in frames]
    if not images:
        raise ValueError("no frames to write")
    palette = _shared_palette(images, colors)
    table = palette.getpalette()[:768]
    table += [0] * (768 - len(table))
    clear = 255  # the transparent index: never a palette colour of the content
    out, previous = [], None
    for image in images:
        index = np.asarray(image.quantize(palette=palette, dither=Image.Dither.NONE))
        delta = index if previous is None else np.where(index == previous, clear, index)
        frame = Image.fromarray(delta.astype(np.uint8), "P")
        frame.putpalette(table)
        out.append(frame)
        previous = index
    buffer = io.BytesIO()
    duration = max(2, int(round(100 / fps))) * 10  # GIF delays are in 1/100 s
    out[0].save(buffer, format="GIF", save_all=True, append_images=out[1:], duration=duration,
                loop=0, optimize=False, disposal=1, transparency=clear)
    atomic.write_bytes(path, buffer.getvalue())
    return len(images)


def _shared_palette(images, colors: int, exact: int = 16):
    """One palette for all frames (no flicker; unchanged regions stay identical, so GIF deltas
    are small): the `exact` most frequent colours of a sample of frames (the floor, text,
    banner) exactly, plus a median cut over the other colours each weighted by the log of its
    pixel count, so that the small agents keep their colours against the floor."""
    from PIL import Image

    sample = images[:: max(1, len(images) // 8)][:8] + [images[-1]]
    pixels = np.concatenate([np.asarray(im.convert("RGB")).reshape(-1, 3) for im in sample])
    wide = pixels.astype(np.int32)
    keys = (wide[:, 0] << 16) | (wide[:, 1] << 8) | wide[:, 2]
    keys, first, counts = np.unique(keys, return_index=True, return_counts=True)
    order = np.argsort(-counts)
    exact = min(exact, len(order), colors - 1)
    fixed = pixels[first[order[:exact]]]
    rest = order[exact:]
    entries = [fixed]
    if len(rest):
        weights = 1 + np.log2(counts[rest]).astype(int)
        swatch = np.repeat(pixels[first[rest]], weights, axis=0)
        side = int(math.ceil(math.sqrt(len(swatch))))
        pad = np.repeat(swatch[-1:], side * side - len(swatch), axis=0)
        strip = Image.fromarray(np.concatenate([swatch, pad]).reshape(side, side, 3), "RGB")
        cut = strip.quantize(colors=colors - exact, method=Image.Quantize.MEDIANCUT)
        used = len(cut.getcolors()) if cut.getcolors() else colors - exact
        entries.append(np.array(cut.getpalette()[: 3 * used], np.uint8).reshape(-1, 3))
    table = np.concatenate(entries)
    palette = Image.new("P", (1, 1))
    palette.putpalette(table.reshape(-1).tolist() + [0] * (768 - table.size))
    return palette


def _gif_image(frame, height: int | None):
    """A frame as a PIL image scaled to `height` pixels (Lanczos: smooth edges)."""
    from PIL import Image

    image = frame if isinstance(frame, Image.Image) else Image.fromarray(frame)
    if height and image.height != height:
        width = int(round(image.width * height / image.height))
        image = image.resize((width, height), Image.LANCZOS)
    return image


def snapshot_path(out, t: float) -> Path:
    """Where the still at time `t` of video `out` goes: ``FILE_t6.0.png`` beside FILE.mp4
    (one decimal, more when needed: ``FILE_t9.25.png``)."""
    out = Path(out)
    label = f"{t:.1f}" if abs(t * 10 - round(t * 10)) < 1e-9 else f"{t:g}"
    return out.with_name(f"{out.stem}_t{label}.png")


def write_snapshots(out, recordings: Sequence[Recording], renderer: FrameRenderer,
                    times: Sequence[float]) -> list[Path]:
    """Writes PNG stills at `times` (whole trajectories so far, unfaded; side by side for
    several recordings) to `snapshot_path(out, t)`; returns the paths.

    Raises:
        ValueError: on a time outside [0, the longest episode's duration] (nothing written).
    """
    from PIL import Image

    from scr_mj import atomic

    duration = max(r.duration for r in recordings)
    for t in times:
        if not 0 <= t <= duration + 1e-9:
            raise ValueError(f"snapshot time {t:g} s is outside the episode (0 to "
                             f"{duration:g} s)")
    paths = []
    frames = iter_frames(recordings, renderer, times=times, trail=math.inf)
    for t, frame in zip(times, frames, strict=True):
        buffer = io.BytesIO()
        Image.fromarray(frame).save(buffer, format="PNG", optimize=True)
        path = snapshot_path(out, t)
        atomic.write_bytes(path, buffer.getvalue())
        paths.append(path)
    return paths


# --------------------------------------------------------------------------------------------
# The `render` command
# --------------------------------------------------------------------------------------------
def _overlay_choice(name: str, policies) -> Callable | None:
    """The ``overlay`` argument of `record_episode` for ``--overlay NAME``.

    Raises:
        ValueError: for an overlay that a chosen policy does not draw.
    """
    if name == "auto":
        return None
    if name == "none":
        return lambda policy, env: None
    for policy in policies:
        kinds = getattr(policy, "overlay_kinds", ())
        if name not in kinds:
            raise ValueError(f"policy {policy.name!r} draws no {name!r} overlay; its overlays: "
                             f"{', '.join(('auto', 'none', *kinds))}")
    return lambda policy, env: policy.overlay(env, kind=name)


def add_render_parser(subparsers) -> None:
    """Registers the ``render`` sub-command on an argparse subparsers object."""
    from scr_mj import scenes
    from scr_mj.arena import DYNAMICS_MODES

    p = subparsers.add_parser("render", help=cmd_render.__doc__, description=cmd_render.__doc__)
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--policy", help="a registered policy, e.g. orca")
    who.add_argument("--policies", help="comma-separated policies rendered side by side on the "
                     "same case, each NAME or NAME=WEIGHTS, e.g. orca,linear")
    p.add_argument("--weights", help="weights file of a learned --policy")
    p.add_argument("--task", default="circle_crossing")
    p.add_argument("--phase", default="test", choices=scenes.PHASES)
    p.add_argument("--case", type=int, default=0)
    p.add_argument("--dynamics", default="dynamic", choices=DYNAMICS_MODES)
    p.add_argument("--out", required=True, help="FILE.mp4 (or FILE.gif for a GIF only)")
    p.add_argument("--gif", action="store_true", help="also write FILE.gif beside FILE.mp4")
    p.add_argument("--gif-size", type=int, default=320,
                   help="GIF height in pixels (320; at most --size)")
    p.add_argument("--gif-fps", type=float, default=10.0,
                   help="GIF frame rate (10; made --fps / an integer)")
    p.add_argument("--size", type=int, default=480, help="panel size in pixels (480)")
    p.add_argument("--camera", default="top", help="top (orthographic, +-6 m) or perspective")
    p.add_argument("--fps", type=float, default=20.0,
                   help="frames per simulated second, also the playback rate (20)")
    p.add_argument("--trail", type=float, default=3.0, help="seconds of fading trail (3)")
    p.add_argument("--hold", type=float, default=1.0,
                   help="seconds the final frame with the outcome banner is held (1)")
    p.add_argument("--msaa", type=int, default=RenderOptions().msaa,
                   help="multisampling (0: fastest; 4: smooth edges, ~1.7x slower)")
    p.add_argument("--snapshots", help="comma-separated times (s) of PNG stills FILE_t<T>.png "
                   "with the trajectories so far, e.g. 6,9.2; a time after the (longest) "
                   "episode's end is an error")
    p.add_argument("--snapshots-only", action="store_true", help="write the stills only")
    p.add_argument("--overlay", default="auto",
                   help="what the policy draws about each human: auto (its default), none, or "
                        "one of its overlays (e.g. attention for SARL, empowerment for SCR)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_render)


def _parse_policies(args) -> list[tuple[str, str | None]]:
    if args.policy is not None:
        return [(args.policy, args.weights)]
    if args.weights is not None:
        raise ValueError("--weights goes with --policy; with --policies give NAME=WEIGHTS")
    items = [item.strip() for item in args.policies.split(",")]
    if not items or any(not item for item in items):
        raise ValueError(f"--policies must be comma-separated names, got {args.policies!r}")
    out = []
    for item in items:
        name, _, weights = item.partition("=")
        out.append((name.strip(), weights.strip() or None))
    return out


def _parse_times(text: str) -> list[float]:
    times = []
    for item in text.split(","):
        try:
            t = float(item)
        except ValueError:
            raise ValueError(f"--snapshots must be comma-separated times in seconds, "
                             f"got {item!r}") from None
        if not (np.isfinite(t) and t >= 0):
            raise ValueError(f"--snapshots times must be >= 0 s, got {item!r}")
        times.append(t)
    return times


def cmd_render(args) -> int:
    """Renders a policy's episode (or several policies' side by side) on one case to an MP4
    (and/or a GIF, PNG stills) with MuJoCo's offscreen renderer."""
    # Before anything imports mujoco: its GL backend is fixed at import (EGL probe, OSMesa
    # fallback).
    ensure_gl_backend(verbose=not args.quiet)
    from scr_mj import atomic, scenes
    from scr_mj.policies import make_policy, policy_factory
    from scr_mj.tasks import ALL_TASKS

    # -- every check before any work -------------------------------------------------------
    if args.task not in ALL_TASKS:
        raise ValueError(f"unknown task {args.task!r}; available: {', '.join(ALL_TASKS)}")
    specs = _parse_policies(args)
    for name, weights in specs:
        policy_factory(name)  # raises on an unknown name
        if weights is not None and not Path(weights).is_file():
            raise ValueError(f"weights file {weights!r} does not exist")
    # Learned policies without --weights load their shipped weights (or say there are none).
    policies = [make_policy(name, weights=weights) for name, weights in specs]
    try:
        scenes.case_rng(args.phase, args.case)
    except ValueError:
        raise ValueError(f"--case {args.case} is out of range for phase {args.phase!r} "
                         f"(0 to {scenes.CASE_COUNTS[args.phase] - 1})") from None
    if args.camera not in CAMERAS:
        raise ValueError(f"unknown camera {args.camera!r}; available: {', '.join(CAMERAS)}")
    _check_size(args.size)
    if not (np.isfinite(args.fps) and 1 <= args.fps <= 120):
        raise ValueError(f"--fps must be in [1, 120], got {args.fps!r}")
    if not (np.isfinite(args.gif_fps) and 1 <= args.gif_fps <= args.fps):
        raise ValueError(f"--gif-fps must be in [1, --fps], got {args.gif_fps!r}")
    if not (isinstance(args.gif_size, int) and MIN_SIZE <= args.gif_size <= MAX_SIZE):
        raise ValueError(f"--gif-size must be in [{MIN_SIZE}, {MAX_SIZE}], got {args.gif_size!r}")
    if args.msaa not in (0, 2, 4, 8):
        raise ValueError(f"--msaa must be 0, 2, 4 or 8, got {args.msaa!r}")
    if not (args.trail >= 0):
        raise ValueError(f"--trail must be >= 0 s, got {args.trail!r}")
    if not (0 <= args.hold <= 10):
        raise ValueError(f"--hold must be in [0, 10] s, got {args.hold!r}")
    out = Path(args.out)
    suffix = out.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"--out must end in .mp4 or .gif, got {args.out!r}")
    times = _parse_times(args.snapshots) if args.snapshots else []
    if args.snapshots_only and not times:
        raise ValueError("--snapshots-only needs --snapshots")
    outputs = []
    if not args.snapshots_only:
        outputs.append(out)
        if args.gif and suffix == ".mp4":
            outputs.append(out.with_suffix(".gif"))
    outputs += [snapshot_path(out, t) for t in times]
    for path in outputs:
        atomic.check_writable(path)
    from scr_mj.tasks import crowd_nav

    limit = crowd_nav.DEFAULT_TIME_LIMIT
    for t in times:
        if t > limit:
            raise ValueError(f"snapshot time {t:g} s is beyond the time limit ({limit:g} s)")
    overlay = _overlay_choice(args.overlay, policies)

    # -- work -------------------------------------------------------------------------------
    from scr_mj.tasks import load

    env = load(args.task, task_kwargs={"phase": args.phase, "case": args.case,
                                       "dynamics": args.dynamics})
    recordings = [record_episode(env, policy, args.case, overlay=overlay, task_name=args.task,
                                 name=label)
                  for policy, (label, _) in zip(policies, specs, strict=True)]
    duration = max(r.duration for r in recordings)
    for t in times:  # the episodes' length is known only now; still nothing written
        if t > duration + 1e-9:
            raise ValueError(f"snapshot time {t:g} s is beyond the end of the episode "
                             f"({duration:g} s)")
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a))
    for r in recordings:
        say(f"{r.policy}: {r.outcome} after {r.duration:.2f} s ({r.steps} steps)")
    gif_height = min(args.gif_size, args.size)  # never upscaled
    with FrameRenderer(env.physics.model, args.size, args.camera,
                       RenderOptions(trail=args.trail, msaa=args.msaa)) as renderer:
        if not args.snapshots_only:
            if suffix == ".gif":
                gif_fps = args.fps / max(1, int(round(args.fps / args.gif_fps)))
                frames = (_gif_image(frame, gif_height) for frame in
                          iter_frames(recordings, renderer, gif_fps, args.hold))
                n = write_gif(out, frames, gif_fps, gif_height)
                say(f"wrote {out} ({n} frames, {out.stat().st_size / 1e3:.0f} kB)")
            else:
                keep = [] if args.gif else None
                every = max(1, int(round(args.fps / args.gif_fps)))

                def frames():
                    for i, frame in enumerate(iter_frames(recordings, renderer, args.fps,
                                                          args.hold)):
                        if keep is not None and i % every == 0:
                            keep.append(_gif_image(frame, gif_height))
                        yield frame

                n = write_video(out, frames(), args.fps)
                say(f"wrote {out} ({n} frames, {out.stat().st_size / 1e3:.0f} kB)")
                if keep is not None:
                    gif = out.with_suffix(".gif")
                    n = write_gif(gif, keep, args.fps / every, gif_height)
                    say(f"wrote {gif} ({n} frames, {gif.stat().st_size / 1e3:.0f} kB)")
        if times:
            for path in write_snapshots(out, recordings, renderer, times):
                say(f"wrote {path}")
    return 0
