"""The typed configuration of a crowd navigation task, and the task version.

`TaskConfig` holds every argument that decides what a task does, checks them all in one place
and is recorded in full (defaults included) in every result file (`TaskConfig.to_dict`). A
config rebuilds its task: ``scr_mj.tasks.from_config(TaskConfig.from_dict(record))``.

`TASK_VERSION` numbers what the tasks do. It goes up with every change that can make the same
config, seed and actions give a different episode (other observations, rewards, events or
scenes); a change that only turns a hang, a crash or a silent corruption into an error does
not count. Results of different task versions are not comparable. The history is in the
documentation's changelog (docs/changelog.md).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping

import numpy as np

from scr_mj import arena, reactions, rewards, scenes, social_force, validation
from scr_mj.social_force import crowd as force_crowd

#: Version of what the tasks do (see the module docstring); recorded with every result.
TASK_VERSION = 1

DEFAULT_TIME_LIMIT = 25.0
CONTROL_TIMESTEP = 0.25
#: Crowd size of the model when the crowd is sampled (the `mixed` rule's largest).
SAMPLED_MAX_HUMANS = max(scenes.MIXED_STATIC_HUMAN_NUM | scenes.MIXED_DYNAMIC_HUMAN_NUM)
#: Most human bodies (and most obstacle pillars) a model may have: MuJoCo's reset puts every
#: body at the origin for one forward pass, and its default memory holds the contacts of a few
#: hundred overlapping discs.
MAX_BODIES = 200
#: Longest control step (s) and longest episode (s) a task accepts.
MAX_CONTROL_TIMESTEP = 10.0
MAX_TIME_LIMIT = 1.0e6
ORCA_PRECISIONS = ("float64", "float32")
#: The humans' behaviour models (`TaskConfig.human_model`).
HUMAN_MODELS = arena.HUMAN_MODELS


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """Every argument of a crowd navigation task, checked when the config is made.

    A bad value raises `scr_mj.validation.ArgumentError` (a ValueError; a value of the wrong
    type raises its subclass `ArgumentTypeError`, also a TypeError) naming the argument and
    the value. Values are stored in plain Python types (numpy scalars become ints and floats,
    obstacles a tuple of float triples, `scene_params` and `reward_params` given as mappings
    their dataclasses), so equal tasks have equal configs up to the choice between
    `obstacles` and ``scene_params.obstacles``.

    Attributes:
        scene_rule: how scenes are drawn: a key of `scr_mj.scenes.SCENE_RULES`
            (``circle_crossing``, ``square_crossing``, ``mixed``, ``static``,
            ``crossing_90``).
        human_num: humans per scene, an int >= 0; ``None`` only for ``mixed`` (CrowdNav's
            sampled crowd sizes, 0 to 5). At most `scr_mj.scenes.crowd_bound` of the rule (a
            crowd that cannot fit); a crowd within it that the draws cannot place makes the
            reset raise `scr_mj.scenes.SceneError`.
        max_humans: human bodies in the model; observations are padded to it. None:
            `human_num` (5 for sampled sizes). At most `MAX_BODIES`.
        robot_visible: whether humans see (and avoid) the robot: with `human_reaction`
            None, True means the reaction ``"avoid"`` and False ``"ignore"``.
        dynamics: ``"dynamic"`` (force-limited servos and contacts) or ``"kinematic"``
            (velocities held exactly, CrowdNav's ``p += v * dt``); see `scr_mj.arena`.
        reward: reward preset, one of `scr_mj.rewards.REWARD_PRESETS`.
        reward_params: reward constants (`scr_mj.rewards.RewardParams`, or a mapping of its
            fields).
        phase: which cases are played: ``"train"``, ``"val"`` or ``"test"``.
        case: first case index of the phase (val 0-99, test 0-499, train 0 to 2**32 - 2002);
            None: case 0 for val and test, a draw from the task's random state for train.
        time_limit: episode length in s (> 0); an episode ends with a timeout after
            ``time_limit / control_timestep`` control steps.
        control_timestep: duration of one control step in s (> 0, at most
            `MAX_CONTROL_TIMESTEP`; CrowdNav's 0.25).
        scene_params: geometry of the scene rules and the agents' attributes
            (`scr_mj.scenes.SceneParams`, or a mapping of its fields). The agents' preferred
            speeds must lie within the velocity servos' range, `scr_mj.arena.CONTROL_LIMIT`.
        orca_precision: the humans' ORCA arithmetic: ``"float64"``, or ``"float32"`` for
            RVO2's (and so CrowdNav's) exact results.
        obstacles: static pillars ``((x, y, radius), ...)`` in every scene, or None for
            ``scene_params.obstacles`` (none by default). Give them here or there, not both
            differently. Everyone avoids them (ORCA with all the responsibility), touching one
            is a collision, drawn humans start and end clear of them; they must not cover
            the robot's start or goal.
        max_obstacles: pillars in the model; observations are padded to it. None: the number
            of obstacles. At most `MAX_BODIES`.
        human_reaction: how the humans react to the robot, one of
            `scr_mj.reactions.REACTIONS` (``avoid``, ``ignore``, ``yield``, ``hurry``;
            docs/human-models.md), or None for what `robot_visible` says. ``"ignore"`` sets
            `robot_visible` False; the other reactions need humans that see the robot, so
            they refuse ``robot_visible=False``. Stored as None for ``avoid`` and ``ignore``
            (which `robot_visible` expresses), so equal tasks have equal configs; `reaction`
            is the name in every case.
        reaction_params: the constants of ``yield`` and ``hurry``
            (`scr_mj.reactions.ReactionParams`, or a mapping of its fields).
        human_model: how the humans move, one of `HUMAN_MODELS`: ``"orca"`` (CrowdNav's ORCA
            humans), ``"sfm"`` (the Social Force Model) or ``"hsfm"`` (the headed Social Force
            Model); see docs/human-models.md.
        human_model_params: the force model's parameters (`scr_mj.social_force.
            SocialForceParams` for ``"sfm"``, `HeadedSocialForceParams` for ``"hsfm"``, or a
            mapping of its fields; ``forces`` of the headed model may be a mapping too); None:
            the model's defaults (stored resolved). Must be None for ``"orca"``. Parameters
            the model would integrate unstably at the task's time step (the kinematic
            sub-step, or the dynamic physics step) are refused with the reason.
        human_groups: k >= 2: the force models' humans walk in groups of k consecutive humans
            of the scene (slots 0..k-1, k..2k-1, ...; a last group of one walks alone), with
            the group terms of Moussaid et al. 2010; 0: no groups.
        human_group_params: the group terms' parameters (`scr_mj.social_force.GroupParams`,
            or a mapping of its fields); None: the defaults (stored resolved when
            `human_groups` >= 2; must be None without groups).
    """

    scene_rule: str = "circle_crossing"
    human_num: int | None = 5
    max_humans: int | None = None
    robot_visible: bool = True
    dynamics: str = "dynamic"
    reward: str = "crowdnav"
    reward_params: rewards.RewardParams = rewards.RewardParams()
    phase: str = "train"
    case: int | None = None
    time_limit: float = DEFAULT_TIME_LIMIT
    control_timestep: float = CONTROL_TIMESTEP
    scene_params: scenes.SceneParams = scenes.SceneParams()
    orca_precision: str = "float64"
    obstacles: tuple | None = None
    max_obstacles: int | None = None
    human_reaction: str | None = None
    reaction_params: reactions.ReactionParams = reactions.ReactionParams()
    human_model: str = "orca"
    human_model_params: object = None
    human_groups: int = 0
    human_group_params: object = None

    def __post_init__(self):
        def store(name, value):
            object.__setattr__(self, name, value)

        store("scene_rule", validation.choice("scene_rule", self.scene_rule, scenes.SCENE_RULES))
        store("human_num", validation.integer("human_num", self.human_num, minimum=0,
                                              maximum=MAX_BODIES, optional=True))
        store("robot_visible", validation.boolean("robot_visible", self.robot_visible))
        store("dynamics", validation.choice("dynamics", self.dynamics, arena.DYNAMICS_MODES))
        store("reward", validation.choice("reward", self.reward, rewards.REWARD_PRESETS))
        store("reward_params", _params("reward_params", self.reward_params,
                                       rewards.RewardParams))
        store("phase", validation.choice("phase", self.phase, scenes.PHASES))
        if self.case is not None:
            scenes.case_rng(self.phase, self.case)  # checks the type and the phase's range
            store("case", int(self.case))
        store("time_limit", validation.real("time_limit", self.time_limit, minimum=0.0,
                                            exclusive_minimum=True, maximum=MAX_TIME_LIMIT))
        store("control_timestep", validation.real(
            "control_timestep", self.control_timestep, minimum=0.0, exclusive_minimum=True,
            maximum=MAX_CONTROL_TIMESTEP))
        store("scene_params", _params("scene_params", self.scene_params, scenes.SceneParams))
        store("orca_precision", validation.choice("orca_precision", self.orca_precision,
                                                  ORCA_PRECISIONS))
        if self.obstacles is not None:
            store("obstacles", tuple(map(tuple, scenes.as_obstacles(self.obstacles).tolist())))
        store("reaction_params", _params("reaction_params", self.reaction_params,
                                         reactions.ReactionParams))
        self._check_reaction()
        self._check_crowd()
        self._check_obstacles()
        self._check_speeds()
        self._check_human_model()

    def _check_reaction(self) -> None:
        if self.human_reaction is None:
            return
        reaction = reactions.check_reaction(self.human_reaction)
        if reaction == "ignore":
            object.__setattr__(self, "robot_visible", False)
        elif not self.robot_visible:
            raise validation.ArgumentError(
                "human_reaction", reaction, f"human_reaction={reaction!r} needs humans that "
                f"see the robot, but robot_visible=False (which means human_reaction="
                f"'ignore'): give one of them")
        object.__setattr__(self, "human_reaction",
                           None if reaction in ("avoid", "ignore") else reaction)

    def _check_crowd(self) -> None:
        if self.human_num is None and self.scene_rule != "mixed":
            raise validation.ArgumentError(
                "human_num", None, f"human_num=None (sampled crowd sizes) needs scene_rule "
                f"'mixed', got {self.scene_rule!r}")
        crowd = self.largest_crowd
        bound = scenes.crowd_bound(self.scene_rule, self.scene_params)
        if crowd > bound:
            p = self.scene_params
            room = {"square_crossing": f"a {p.square_width:g} m square",
                    "mixed": f"the mixed scenes (circle of radius {p.circle_radius:g} m, "
                             f"{p.square_width:g} m square, {scenes.STATIC_BOX[0]:g} x "
                             f"{scenes.STATIC_BOX[1]:g} m box)",
                    }.get(self.scene_rule, f"a circle of radius {p.circle_radius:g} m")
            raise validation.ArgumentError(
                "human_num", self.human_num,
                f"human_num={crowd} cannot fit in {self.scene_rule!r} scenes: at most {bound} "
                f"humans of radius {p.human_radius_range[0]:g} m, kept discomfort_dist "
                f"{p.discomfort_dist:g} m apart, fit in {room}")
        max_humans = validation.integer("max_humans", self.max_humans, minimum=crowd,
                                        maximum=MAX_BODIES, optional=True)
        object.__setattr__(self, "max_humans", max_humans)

    def _check_obstacles(self) -> None:
        given, fixed = self.obstacles, self.scene_params.obstacles
        if given is not None and fixed and fixed != given:
            raise validation.ArgumentError(
                "obstacles", given, f"obstacles={list(given)} and scene_params.obstacles="
                f"{list(fixed)} differ: give one of them")
        count = len(self.all_obstacles)
        if count > MAX_BODIES:
            raise validation.ArgumentError(
                "obstacles", given, f"at most {MAX_BODIES} obstacles, got {count}")
        object.__setattr__(self, "max_obstacles", validation.integer(
            "max_obstacles", self.max_obstacles, minimum=count, maximum=MAX_BODIES,
            optional=True))
        scenes.check_obstacles_clear(scenes.Scene.make(
            scenes.ROBOT_START, scenes.ROBOT_GOAL, robot_radius=self.scene_params.robot_radius,
            obstacles=self.all_obstacles))

    def _check_speeds(self) -> None:
        p, limit = self.scene_params, arena.CONTROL_LIMIT
        for name, speed in (("robot_v_pref", p.robot_v_pref),
                            ("human_v_pref", p.human_v_pref_range[1])):
            if speed > limit:
                raise validation.ArgumentError(
                    f"scene_params.{name}", speed, f"scene_params.{name}={speed:g} m/s is "
                    f"beyond the velocity servos' range of {limit:g} m/s per axis")
        factor = self.reaction_params.hurry_speed_factor
        if self.reaction == "hurry" and p.human_v_pref_range[1] * factor > limit:
            raise validation.ArgumentError(
                "reaction_params.hurry_speed_factor", factor,
                f"reaction_params.hurry_speed_factor={factor:g} takes the humans' preferred "
                f"speed of up to {p.human_v_pref_range[1]:g} m/s beyond the velocity servos' "
                f"range of {limit:g} m/s per axis")

    def _check_human_model(self) -> None:
        def store(name, value):
            object.__setattr__(self, name, value)

        model = validation.choice("human_model", self.human_model, HUMAN_MODELS)
        store("human_model", model)
        groups = validation.integer("human_groups", self.human_groups, minimum=0,
                                    maximum=MAX_BODIES)
        if groups == 1:
            raise validation.ArgumentError(
                "human_groups", groups, "human_groups=1 forms no group: give 0 (no groups) "
                "or a group size >= 2")
        store("human_groups", groups)
        if model == "orca":
            for name in ("human_model_params", "human_group_params"):
                if getattr(self, name) is not None:
                    raise validation.ArgumentError(
                        name, getattr(self, name), f"{name} is for the force models ('sfm', "
                        f"'hsfm'); human_model='orca' takes none")
            if groups:
                raise validation.ArgumentError(
                    "human_groups", groups, f"human_groups={groups} needs a force model "
                    f"('sfm' or 'hsfm'); ORCA humans walk alone")
            return
        kind = (social_force.HeadedSocialForceParams if model == "hsfm"
                else social_force.SocialForceParams)
        params = self.human_model_params
        if params is None:
            params = force_crowd.default_params(model)
        elif isinstance(params, Mapping) and model == "hsfm" and isinstance(
                params.get("forces"), Mapping):
            params = dict(params, forces=_model_params(
                "human_model_params.forces", params["forces"], social_force.SocialForceParams))
        store("human_model_params", _model_params("human_model_params", params, kind))
        group_params = self.human_group_params
        if not groups and group_params is not None:
            raise validation.ArgumentError(
                "human_group_params", group_params, "human_group_params needs human_groups "
                ">= 2")
        if groups:
            group_params = social_force.GroupParams() if group_params is None else group_params
            store("human_group_params", _model_params("human_group_params", group_params,
                                                      social_force.GroupParams))
        p = self.scene_params
        r_min = p.human_radius_range[0]
        try:
            force_crowd.check_model_stability(
                self.human_model_params, self.dynamics, self.control_timestep,
                self.physics_timestep, max_v_pref=p.human_v_pref_range[1],
                min_contact_distance=min(2 * r_min, r_min + p.robot_radius),
                group_params=self.human_group_params)
        except ValueError as error:
            raise validation.ArgumentError("human_model_params", self.human_model_params,
                                           f"human_model_params: {error}") from None

    # -- what follows from the arguments -------------------------------------------------
    @property
    def reaction(self) -> str:
        """The humans' reaction to the robot (`scr_mj.reactions.REACTIONS`): `human_reaction`,
        or ``"avoid"``/``"ignore"`` from `robot_visible`."""
        if self.human_reaction is not None:
            return self.human_reaction
        return "avoid" if self.robot_visible else "ignore"

    @property
    def physics_timestep(self) -> float:
        """The physics step (s): the control step in steps of about
        `scr_mj.arena.DYNAMIC_TIMESTEP` (dynamic), or the whole control step (kinematic)."""
        if self.dynamics == "dynamic":
            return self.control_timestep / max(1, round(self.control_timestep
                                                        / arena.DYNAMIC_TIMESTEP))
        return self.control_timestep

    @property
    def largest_crowd(self) -> int:
        """The most humans a scene of this task has (`human_num`, or the sampled sizes'
        largest)."""
        return SAMPLED_MAX_HUMANS if self.human_num is None else self.human_num

    @property
    def human_bodies(self) -> int:
        """Human bodies in the model: `max_humans`, or the largest crowd."""
        return self.largest_crowd if self.max_humans is None else self.max_humans

    @property
    def all_obstacles(self) -> tuple:
        """The pillars of every scene: `obstacles`, or ``scene_params.obstacles``."""
        return self.scene_params.obstacles if self.obstacles is None else self.obstacles

    @property
    def obstacle_bodies(self) -> int:
        """Obstacle pillars in the model: `max_obstacles`, or the number of obstacles."""
        return len(self.all_obstacles) if self.max_obstacles is None else self.max_obstacles

    @functools.cached_property
    def resolved_scene_params(self) -> scenes.SceneParams:
        """`scene_params` with the obstacles of `all_obstacles` (what the scene rule draws
        with)."""
        return dataclasses.replace(self.scene_params, obstacles=self.all_obstacles)

    def draw_scene(self, case: int, rng: np.random.RandomState | None = None) -> scenes.Scene:
        """Case `case` of the config's phase: its scene rule's draw from the case's seed (the
        same scene for every task, or batch of scenes, of this config); `rng`, if given, is
        reseeded for the draws instead of a new RandomState.

        Raises:
            ValueError: on a case out of the phase's range; `scr_mj.scenes.SceneError` if the
                crowd does not fit.
        """
        rule = scenes.SCENE_RULES[self.scene_rule]
        return rule(scenes.case_rng(self.phase, case, rng), self.human_num,
                    self.resolved_scene_params)

    # -- records ------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """Every field, defaults included, as JSON-ready plain values (obstacles as lists)."""
        return _plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: Mapping) -> TaskConfig:
        """The config of a `to_dict` record. Fields the record lacks take their defaults (a
        record written before the field existed, when the default was what the task did).

        Raises:
            ValueError: on an unknown field or a bad value.
        """
        if not isinstance(data, Mapping):
            raise validation.ArgumentTypeError(
                "task config", data, f"a task config record must be a mapping, got "
                f"{type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise validation.ArgumentError(
                "task config", data, f"unknown task argument(s) {unknown}; known: "
                f"{sorted(known)}")
        return cls(**data)


def field_names() -> tuple[str, ...]:
    """Names of the `TaskConfig` fields (the task arguments), in order."""
    return tuple(f.name for f in dataclasses.fields(TaskConfig))


def _params(name: str, value, kind):
    """`value` as a `kind` dataclass (`SceneParams`, `RewardParams`): as it is, or made from
    a mapping of its fields."""
    if isinstance(value, kind):
        return value
    if not isinstance(value, Mapping):
        raise validation.ArgumentTypeError(
            name, value, f"{name} must be a {kind.__name__} or a mapping of its fields, got "
            f"{type(value).__name__}")
    fields = {f.name for f in dataclasses.fields(kind)}
    unknown = sorted(set(value) - fields)
    if unknown:
        raise validation.ArgumentError(name, value, f"{name} has unknown field(s) {unknown}; "
                                       f"known: {sorted(fields)}")
    return kind(**value)


def _model_params(name: str, value, kind):
    """`_params` for the human models' parameter dataclasses, whose own checks raise
    ValueError: as an `ArgumentError` naming the task argument."""
    try:
        return _params(name, value, kind)
    except validation.ArgumentError:
        raise
    except (TypeError, ValueError) as error:
        raise validation.ArgumentError(name, value, f"{name}: {error}") from None


def _plain(value):
    """Tuples as lists, recursively (JSON's arrays)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value
