"""``scr-mj render``: a policy's episode (or several side by side) as an MP4, a GIF or PNG stills.

    scr-mj render --policy orca --task circle_crossing --phase test --case 0 \
        --out videos/orca.mp4 [--gif] [--camera top|perspective] [--size 480] [--fps 20] \
        [--dynamics dynamic|kinematic] [--human-model orca|sfm|hsfm] [--snapshots 6,9.2] \
        [--msaa 4]
    scr-mj render --policies orca,linear --case 0 --out videos/orca_vs_linear.mp4

``--policies`` renders several policies' episodes of the same case side by side (each NAME or
NAME=WEIGHTS); ``--gif`` also writes FILE.gif (320 px, 10 fps), an ``.gif`` out path writes
only the GIF; ``--snapshots`` writes PNG stills FILE_t6.0.png with the whole trajectories so
far (a time after the end of the longest episode is an error, raised before anything is
written). Bad input is an error naming it, before any work.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from scr_mj import atomic, scenes
from scr_mj.cli import args as cli_args
from scr_mj.rendering import (
    CAMERAS,
    MAX_SIZE,
    MIN_SIZE,
    FrameRenderer,
    RenderOptions,
    ensure_gl_backend,
    iter_frames,
    snapshot_path,
    write_gif,
    write_snapshots,
    write_video,
)
from scr_mj.rendering.writers import gif_image
from scr_mj.validation import NONNEGATIVE

MAX_FPS = 120
MAX_HOLD = 10
MSAA = (0, 2, 4, 8)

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


def add_parser(subparsers) -> None:
    p = cli_args.add_parser(subparsers, "render", run)
    who = p.add_mutually_exclusive_group(required=True)
    cli_args.policy_option(who, required=False)
    who.add_argument("--policies", metavar="NAMES",
                     help="comma-separated policies rendered side by side on the same case, each "
                          "NAME or NAME=WEIGHTS, e.g. orca,linear")
    p.add_argument("--weights", metavar="FILE",
                   help="weights file of a learned --policy (default: its shipped weights)")
    cli_args.task_option(p)
    cli_args.phase_option(p)
    p.add_argument("--case", type=cli_args.nonnegative_int, default=0,
                   help="the case (seeded scene) of the phase")
    cli_args.dynamics_option(p)
    cli_args.reaction_option(p)
    cli_args.human_model_option(p)
    p.add_argument("--out", required=True, metavar="FILE",
                   help="FILE.mp4 (or FILE.gif for a GIF only)")
    p.add_argument("--gif", action="store_true", help="also write FILE.gif beside FILE.mp4")
    p.add_argument("--gif-size", type=cli_args.int_in(MIN_SIZE, MAX_SIZE), default=320,
                   metavar="PX", help="GIF height in pixels (at most --size)")
    p.add_argument("--gif-fps", type=cli_args.float_in(1, MAX_FPS), default=10.0, metavar="FPS",
                   help="GIF frame rate (at most --fps; made --fps / an integer)")
    p.add_argument("--size", type=cli_args.int_in(MIN_SIZE, MAX_SIZE), default=480, metavar="PX",
                   help="panel width and height in pixels (even)")
    p.add_argument("--camera", default="top", choices=CAMERAS,
                   help="top (orthographic, +-6 m) or perspective")
    p.add_argument("--fps", type=cli_args.float_in(1, MAX_FPS), default=20.0, metavar="FPS",
                   help="frames per simulated second, also the playback rate")
    p.add_argument("--trail", type=cli_args.nonnegative_float, default=3.0, metavar="S",
                   help="seconds of fading trail behind each agent")
    p.add_argument("--hold", type=cli_args.float_in(0, MAX_HOLD), default=1.0, metavar="S",
                   help="seconds the final frame with the outcome banner is held")
    p.add_argument("--msaa", type=int, choices=MSAA, default=RenderOptions().msaa,
                   help="multisampling (0: fastest; 4: smooth edges, slower)")
    p.add_argument("--snapshots", type=snapshot_times, metavar="TIMES",
                   help="comma-separated times (s) of PNG stills FILE_t<T>.png with the "
                        "trajectories so far, e.g. 6,9.2; a time after the (longest) episode's "
                        "end is an error")
    p.add_argument("--snapshots-only", action="store_true", help="write the stills only")
    p.add_argument("--overlay", default="auto",
                   help="what the policy draws about each human: auto (its default), none, or "
                        "one of its overlays (e.g. attention for SARL, empowerment for SCR)")
    p.add_argument("--quiet", action="store_true", help="no messages but errors")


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


def snapshot_times(text: str) -> list[float]:
    """An argparse ``type``: comma-separated times in seconds (each a finite number >= 0)."""
    try:
        return [NONNEGATIVE.parse(item) for item in text.split(",")]
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"comma-separated times in seconds: {error}") from None


def run(args) -> int:
    """Renders a policy's episode (or several policies' side by side) on one case to an MP4
    (and/or a GIF, PNG stills) with MuJoCo's offscreen renderer."""
    # Before anything imports mujoco: its GL backend is fixed at import (EGL probe, OSMesa
    # fallback).
    ensure_gl_backend(verbose=not args.quiet)
    # Only now (mujoco fixes its GL backend when imported): the simulator, the policies.
    from scr_mj.evaluation import record_episode
    from scr_mj.policies import make_policy, policy_factory
    from scr_mj.tasks import ALL_TASKS, crowd_nav, load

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
    if args.size % 2:
        raise ValueError(f"--size must be an even number of pixels, got {args.size}")
    if args.gif_fps > args.fps:
        raise ValueError(f"--gif-fps must be at most --fps ({args.fps:g}), got {args.gif_fps:g}")
    out = Path(args.out)
    suffix = out.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"--out must end in .mp4 or .gif, got {args.out!r}")
    times = args.snapshots or []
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
    limit = crowd_nav.DEFAULT_TIME_LIMIT
    for t in times:
        if t > limit:
            raise ValueError(f"snapshot time {t:g} s is beyond the time limit ({limit:g} s)")
    overlay = _overlay_choice(args.overlay, policies)

    # -- work -------------------------------------------------------------------------------
    env = load(args.task, task_kwargs={"phase": args.phase, "case": args.case,
                                       "dynamics": args.dynamics,
                                       **cli_args.reaction_kwargs(args),
                                       **cli_args.human_model_kwargs(args)})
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
                frames = (gif_image(frame, gif_height) for frame in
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
                            keep.append(gif_image(frame, gif_height))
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
