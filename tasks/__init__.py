"""scr_mj's dm_control tasks: a robot crossing a crowd of ORCA humans on MuJoCo physics.

Usage, as with dm_control's suite::

    from scr_mj.tasks import load
    env = load("circle_crossing", task_kwargs={"phase": "test", "case": 0})
    timestep = env.reset()
    while not timestep.last():
        timestep = env.step([0.0, 1.0])
    print(env.task.last_step.event)

Every factory takes ``time_limit``, ``random`` and ``environment_kwargs`` (passed on to
`dm_control.rl.control.Environment`) plus the task arguments, the fields of `TaskConfig`
(``human_num``, ``robot_visible``, ``dynamics``, ``reward``, ``phase``, ``case``, ...), and
returns a `control.Environment`. `task_config` gives a registered task's full config for some
arguments, `from_config` builds the environment of a config, and ``env.task.config`` is the
config of an environment. `TASK_VERSION` numbers what the tasks do (docs/changelog.md).

The action is the robot's velocity (vx, vy) in m/s in the box [-v_pref, v_pref]^2, with its
norm clipped to v_pref (the disc; the spec's name says so). The observation's columns are named
by `OBSERVATION_FIELDS` (``env.task.observation_fields()``).
"""

from __future__ import annotations

import dataclasses
import functools

from dm_control.rl import control
from dm_control.utils import containers

from scr_mj import arena

from .config import (
    CONTROL_TIMESTEP,
    DEFAULT_TIME_LIMIT,
    HUMAN_MODELS,
    TASK_VERSION,
    TaskConfig,
    field_names,
)
from .crowd_nav import (
    ACTION_NAME,
    EVENTS,
    HUMAN_FIELDS,
    OBSERVATION_FIELDS,
    OBSTACLE_FIELDS,
    ROBOT_FIELDS,
    CrowdNavTask,
    Lookahead,
    Physics,
    StepInfo,
    make_crowd,
)

SUITE = containers.TaggedTasks()

#: The pillars of `circle_crossing_pillars` (x, y, radius in m): one on the robot's straight
#: path at the centre, where the crossing humans meet, and two beside it; all well inside the
#: start circle (humans are redrawn where they would start or end too close to one).
PILLARS = ((0.0, 0.0, 0.4), (-1.6, 1.4, 0.3), (1.6, -1.4, 0.3))

__all__ = [
    "ACTION_NAME", "ALL_TASKS", "CONTROL_TIMESTEP", "CrowdNavTask", "DEFAULT_TIME_LIMIT",
    "EVENTS", "HUMAN_FIELDS", "HUMAN_MODELS", "Lookahead", "OBSERVATION_FIELDS",
    "OBSTACLE_FIELDS", "PILLARS", "Physics", "ROBOT_FIELDS", "StepInfo", "SUITE", "TASK_VERSION",
    "TaskConfig", "from_config", "load", "make_crowd", "make_environment", "task_config",
]

#: Task arguments a factory takes besides time_limit (the config's fields but the rule).
_TASK_KWARGS = frozenset(field_names()) - {"scene_rule", "time_limit", "control_timestep"}


@functools.lru_cache(maxsize=16)
def _arena_xml(num_humans: int, dynamics: str, num_obstacles: int, human_model: str) -> str:
    return arena.build_arena_xml(num_humans, dynamics, num_obstacles=num_obstacles,
                                 human_model=human_model)


def _check_known(task_kwargs: dict) -> None:
    unknown = set(task_kwargs) - _TASK_KWARGS
    if unknown:
        raise ValueError(
            f"unknown task keyword argument(s) {sorted(unknown)}; known: {sorted(_TASK_KWARGS)}"
        )


def from_config(config: TaskConfig, random=None, environment_kwargs=None
                ) -> control.Environment:
    """Builds the physics and the task of `config` and wraps them in an Environment.

    Args:
        config: the task's arguments.
        random: seed or RandomState of the task (its train-phase stream).
        environment_kwargs: keyword arguments of `control.Environment` (the time limit and
            the control step come from the config).

    Raises:
        ValueError: on reserved or bad environment arguments.
    """
    if not isinstance(config, TaskConfig):
        raise TypeError(f"config must be a TaskConfig, got {type(config).__name__}")
    environment_kwargs = dict(environment_kwargs or {})
    for reserved in ("time_limit", "control_timestep"):
        if reserved in environment_kwargs:
            raise ValueError(f"pass {reserved!r} to the task factory, not in environment_kwargs")
    task = CrowdNavTask.from_config(config, random=random)
    physics = Physics.from_xml_string(_arena_xml(task.max_humans, task.dynamics,
                                                 task.max_obstacles, config.human_model))
    control_timestep = config.control_timestep
    if task.dynamics == "dynamic":
        substeps = max(1, round(control_timestep / arena.DYNAMIC_TIMESTEP))
    else:
        substeps = 1  # motion is linear within a control step: one physics step is exact
    physics.model.opt.timestep = control_timestep / substeps
    return control.Environment(
        physics, task, time_limit=config.time_limit, control_timestep=control_timestep,
        **environment_kwargs,
    )


def make_environment(
    scene_rule: str,
    time_limit: float = DEFAULT_TIME_LIMIT,
    random=None,
    environment_kwargs=None,
    control_timestep: float = CONTROL_TIMESTEP,
    **task_kwargs,
) -> control.Environment:
    """Builds the physics and the task for `scene_rule` and wraps them in an Environment.

    Raises:
        ValueError: on an unknown keyword argument or a bad value (naming it).
    """
    _check_known(task_kwargs)
    config = TaskConfig(scene_rule=scene_rule, time_limit=time_limit,
                        control_timestep=control_timestep, **task_kwargs)
    return from_config(config, random=random, environment_kwargs=environment_kwargs)


def _config(scene_rule: str, fixed: dict, defaults: dict, kwargs: dict) -> TaskConfig:
    """The config of `scene_rule` with the arguments `kwargs` over `defaults`, and `fixed`."""
    kwargs = {**defaults, **kwargs}
    config = TaskConfig(scene_rule=scene_rule, **kwargs)  # checks the values given
    clash = {k for k in set(kwargs) & set(fixed) if getattr(config, k) != fixed[k]}
    if clash:
        name = sorted(clash)[0]
        raise ValueError(
            f"{name}={kwargs[name]!r} conflicts with this task, which fixes {name}="
            f"{fixed[name]!r}; use the task without the suffix instead"
        )
    return dataclasses.replace(config, **fixed) if fixed else config


def _factory(scene_rule: str, fixed: dict, defaults: dict):
    """A suite-style factory for `scene_rule` with some task arguments fixed or defaulted."""

    def factory(time_limit=DEFAULT_TIME_LIMIT, random=None, environment_kwargs=None, **kwargs):
        _check_known(kwargs)
        config = _config(scene_rule, fixed, defaults, {**kwargs, "time_limit": time_limit})
        return from_config(config, random=random, environment_kwargs=environment_kwargs)

    return factory


_TASKS = {
    # name: (scene rule, fixed task arguments, default task arguments, tags)
    "circle_crossing": ("circle_crossing", {}, {}, ("benchmarking", "paper")),
    "square_crossing": ("square_crossing", {}, {}, ("benchmarking",)),
    "circle_crossing_invisible": ("circle_crossing", {"robot_visible": False}, {},
                                  ("benchmarking", "paper", "invisible")),
    "square_crossing_invisible": ("square_crossing", {"robot_visible": False}, {},
                                  ("benchmarking", "invisible")),
    # CrowdNav's mixed training scenes, with its sampled crowd sizes (0-5 humans).
    "mixed": ("mixed", {}, {"human_num": None}, ("training", "variable_crowd")),
    "static": ("static", {}, {}, ("extra",)),
    # The user study's scene: one human crossing the robot's path at 90 degrees.
    "crossing_90": ("crossing_90", {}, {"human_num": 1}, ("interactive",)),
    # Circle crossing around three static pillars, one on the robot's straight path.
    "circle_crossing_pillars": ("circle_crossing", {}, {"obstacles": PILLARS},
                                ("benchmarking", "obstacles")),
}

for _name, (_rule, _fixed, _defaults, _tags) in _TASKS.items():
    _fn = _factory(_rule, _fixed, _defaults)
    _fn.__name__ = _name
    _fn.__qualname__ = _name
    _fn.__doc__ = f"The {_rule!r} scenes" + (
        f" with {', '.join(f'{k}={v!r}' for k, v in _fixed.items())}" if _fixed else ""
    ) + (f" (defaults: {', '.join(f'{k}={v!r}' for k, v in _defaults.items())})"
         if _defaults else "") + "."
    SUITE.add(*_tags)(_fn)

#: Names of every registered task.
ALL_TASKS = tuple(SUITE)


def task_config(task_name: str, **task_kwargs) -> TaskConfig:
    """The full config of registered task `task_name` with `task_kwargs` (the arguments its
    factory takes besides ``random`` and ``environment_kwargs``), as `load` builds it.

    Raises:
        ValueError: on an unknown task name, an unknown argument or a bad value.
    """
    if task_name not in SUITE:
        raise ValueError(f"unknown task {task_name!r}; available: {', '.join(ALL_TASKS)}")
    rule, fixed, defaults, _ = _TASKS[task_name]
    _check_known({k: v for k, v in task_kwargs.items() if k != "time_limit"})
    return _config(rule, fixed, defaults, task_kwargs)


def load(task_name: str, task_kwargs=None, environment_kwargs=None) -> control.Environment:
    """Returns the environment of a registered task.

    Args:
        task_name: a name in `ALL_TASKS`.
        task_kwargs: keyword arguments of the task factory (``time_limit``, ``random`` and the
            `CrowdNavTask` arguments).
        environment_kwargs: keyword arguments of `control.Environment`.

    Raises:
        ValueError: on an unknown task name (or bad task arguments).
    """
    if task_name not in SUITE:
        raise ValueError(f"unknown task {task_name!r}; available: {', '.join(ALL_TASKS)}")
    return SUITE[task_name](environment_kwargs=environment_kwargs, **(task_kwargs or {}))
