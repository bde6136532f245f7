"""The training configuration: the paper's schedule by default (docs/policies.md, "Training")."""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

try:
    import tomllib
except ImportError:  # Python 3.10: the same parser as a package
    import tomli as tomllib

from scr_mj import atomic, files
from scr_mj.arena import DYNAMICS_MODES
from scr_mj.rewards import REWARD_PRESETS
from scr_mj.scenes import CASE_COUNTS
from scr_mj.validation import (
    NONNEGATIVE,
    NONNEGATIVE_INT,
    POSITIVE,
    POSITIVE_INT,
    UNIT_INTERVAL,
    Range,
)

#: Named sets of settings (``scr-mj train --schedule NAME``); the defaults are the paper's.
#: ``scr_fast``: SCR's empowerment networks trained on every 10th batch, the value-target
#: bonus from a snapshot of them taken every 5000 steps (`scr_mj.training.scr`).
#: ``scr_bf16``: the SCR code's schedule with the empowerment networks' matrix products in
#: bfloat16 (`scr_mj.empowerment`; fast only on CPUs with AMX or AVX512-BF16).
SCHEDULES = {
    "default": {},
    "scr_fast": {"empowerment_every": 10, "scr_bonus": "snapshot", "bonus_refresh": 5000},
    "scr_bf16": {"empowerment_precision": "bfloat16"},
}


#: Policies a setting applies to (`TrainConfig.applies`), when not all of them.
SCR_ONLY = ("scr",)
#: ``with_om``: the policies whose networks may read the occupancy maps (sarl_om and scr
#: always do).
OM_OPTIONAL = ("cadrl", "lstm_rl", "sarl", "ib")
#: Seeds: python's, numpy's and torch's generators all take these.
SEEDS = Range(integer=True, low=0, high=2**32 - 1)
#: ``choices`` of a setting whose allowed values are defined by a torch-side module.
_DEFERRED = "deferred"


@functools.cache
def _deferred_choices() -> dict[str, tuple[str, ...]]:
    """The allowed values of the settings that torch-side modules define."""
    # On first use: these modules import torch (seconds), and the command line's parser reads
    # TrainConfig's fields whatever the command.
    from scr_mj.empowerment import PRECISIONS, PRESETS
    from scr_mj.policies.value import VALUE_POLICIES
    from scr_mj.training.scr import BLENDS, BONUS_SOURCES

    return {"policy": tuple(VALUE_POLICIES), "scr_blend": tuple(BLENDS),
            "scr_bonus": tuple(BONUS_SOURCES), "empowerment": tuple(PRESETS),
            "empowerment_precision": tuple(PRECISIONS)}


def _setting(default, *, numbers: Range | None = None, choices=None,
             policies: tuple[str, ...] | None = None):
    """A `TrainConfig` field: its default, the `numbers` or `choices` it accepts, and the
    `policies` it applies to (None: all)."""
    return dataclasses.field(default=default, metadata={
        "numbers": numbers, "choices": choices, "policies": policies})


@dataclasses.dataclass
class TrainConfig:
    """Everything a training run depends on; saved as ``config.json`` in the run folder.

    Attributes:
        policy: registry name of the policy trained: cadrl, lstm_rl, sarl, sarl_om, ib or scr.
        seed: the one seed of python, numpy and torch (exploration draws from its own
            generator seeded from it).
        task: scene rule of the training task.
        human_num: humans per training scene (None: the policy's default, 1 for CADRL, which
            CrowdNav trains on single-human scenes, else 5).
        robot_visible: whether humans see the robot (None: the policy's default, False for ib).
        dynamics: physics mode of the training task (dynamic or kinematic).
        reward: reward preset.
        with_om: SARL with occupancy maps (61 inputs) instead of the 13-feature rows (sarl_om
            and scr always read them).
        il_episodes: ORCA demonstration episodes (CrowdNav: 3000).
        il_epochs: imitation epochs over the demonstrations.
        il_lr: imitation learning rate (SGD, momentum 0.9).
        il_safety_space: the ORCA demonstrator's safety space (m).
        episodes: RL training episodes.
        rl_lr: RL learning rate (SGD, momentum 0.9).
        batches_per_episode: optimiser steps after each RL episode.
        batch_size: transitions per optimiser step.
        target_update: episodes between target-network updates.
        epsilon_start: initial exploration probability.
        epsilon_end: final exploration probability.
        epsilon_decay: episodes over which epsilon decays linearly.
        capacity: replay memory size (transitions).
        td_targets: ``sampled``: r + discount * V_target(s') recomputed each time a transition
            is sampled; ``frozen``: computed once at insertion (CrowdNav; docs/policies.md,
            "Training").
        keep_timeouts: store timed-out episodes too (CrowdNav drops them).
        val_every: RL episodes between validations (0: never).
        val_episodes: validation episodes (the first cases of the val phase).
        checkpoint_every: RL episodes between checkpoints.
        scr_blend: how SCR blends the humans' empowerment into the value targets: ``code``,
            ``additive``, ``paper_eq7`` or ``additive_centered`` (`scr_mj.training.scr`).
        scr_beta: the blend weight (None: 0.1 for code/additive, 0.25 for paper_eq7).
        empowerment_every: SCR's empowerment networks take their training step on every
            k-th optimiser step (1: on every batch, the SCR code's schedule).
        scr_bonus: where SCR's value-target bonus comes from: ``live`` (the SCR code): the
            current empowerment networks' estimate on the batch (a forward pass of its own on
            batches without an empowerment step); ``snapshot``: each memory row's bonus from
            a copy of the empowerment networks taken every `bonus_refresh` optimiser steps,
            cached per row like V_target (a target network for the bonus term).
        bonus_refresh: optimiser steps between the snapshots of ``snapshot`` (5000: every 50
            RL episodes, the target network's period).
        empowerment: preset of the empowerment networks (`EmpowermentConfig.preset`):
            ``scr_mj`` (default: Gaussian transition, actions bounded before it, one
            interaction layer; the code's networks otherwise) because with the code's and the
            paper's networks the estimate does not tell a free human from a boxed-in one
            (tests/test_empowerment.py); ``code`` and ``paper`` reproduce those.
        empowerment_precision: arithmetic of SCR's empowerment networks' matrix products in
            training: ``float32``, or ``bfloat16`` (`torch.autocast`; the weights, gradients,
            optimisers and everything after the output layers stay float32); fast only on
            CPUs with AMX or AVX512-BF16 (docs/speed.md).
        workers: processes for the demonstration and validation episodes.
        torch_threads: torch intra-op threads of the training process.
    """

    policy: str = _setting("sarl", choices=_DEFERRED)
    seed: int = _setting(0, numbers=SEEDS)
    task: str = "circle_crossing"
    human_num: int | None = _setting(None, numbers=NONNEGATIVE_INT)
    robot_visible: bool | None = None
    dynamics: str = _setting("dynamic", choices=DYNAMICS_MODES)
    reward: str = _setting("crowdnav", choices=REWARD_PRESETS)
    with_om: bool = _setting(False, policies=OM_OPTIONAL)
    il_episodes: int = _setting(3000, numbers=NONNEGATIVE_INT)
    il_epochs: int = _setting(50, numbers=NONNEGATIVE_INT)
    il_lr: float = _setting(0.01, numbers=POSITIVE)
    il_safety_space: float = _setting(0.15, numbers=NONNEGATIVE)
    episodes: int = _setting(10000, numbers=NONNEGATIVE_INT)
    rl_lr: float = _setting(1e-3, numbers=POSITIVE)
    batches_per_episode: int = _setting(100, numbers=POSITIVE_INT)
    batch_size: int = _setting(100, numbers=POSITIVE_INT)
    target_update: int = _setting(50, numbers=POSITIVE_INT)
    epsilon_start: float = _setting(0.5, numbers=UNIT_INTERVAL)
    epsilon_end: float = _setting(0.1, numbers=UNIT_INTERVAL)
    epsilon_decay: int = _setting(4000, numbers=POSITIVE_INT)
    capacity: int = _setting(100000, numbers=POSITIVE_INT)
    td_targets: str = _setting("sampled", choices=("sampled", "frozen"))
    keep_timeouts: bool = False
    val_every: int = _setting(1000, numbers=NONNEGATIVE_INT)
    val_episodes: int = _setting(100, numbers=Range(integer=True, low=1,
                                                   high=CASE_COUNTS["val"]))
    checkpoint_every: int = _setting(250, numbers=POSITIVE_INT)
    scr_blend: str = _setting("code", choices=_DEFERRED, policies=SCR_ONLY)
    scr_beta: float | None = _setting(None, numbers=UNIT_INTERVAL, policies=SCR_ONLY)
    empowerment_every: int = _setting(1, numbers=POSITIVE_INT, policies=SCR_ONLY)
    scr_bonus: str = _setting("live", choices=_DEFERRED, policies=SCR_ONLY)
    bonus_refresh: int = _setting(5000, numbers=POSITIVE_INT, policies=SCR_ONLY)
    empowerment: str = _setting("scr_mj", choices=_DEFERRED, policies=SCR_ONLY)
    empowerment_precision: str = _setting("float32", choices=_DEFERRED, policies=SCR_ONLY)
    workers: int = _setting(2, numbers=POSITIVE_INT)
    torch_threads: int = _setting(2, numbers=POSITIVE_INT)

    def __post_init__(self):
        for field in dataclasses.fields(self):
            setattr(self, field.name, self._checked(field, getattr(self, field.name)))
        if self.human_num is None:
            self.human_num = 1 if self.policy == "cadrl" else 5
        if self.robot_visible is None:
            self.robot_visible = self.policy != "ib"
        if self.il_episodes == 0 and self.episodes == 0:
            raise ValueError("nothing to train: il_episodes and episodes are both 0")

    @classmethod
    def _checked(cls, field: dataclasses.Field, value):
        """`value` of `field`, checked against its type, numbers or choices.

        Raises:
            ValueError: naming the setting and the value.
        """
        name = field.name
        optional = field.default is None
        if value is None and optional:
            return None
        numbers = field.metadata.get("numbers")
        if numbers is not None:
            return numbers.check(value, name)
        kind = field.type.split(" | ")[0]  # "str", "bool", "int | None", ...
        if kind == "bool" and not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        if kind == "str":
            choices = cls.choices(name)
            if not isinstance(value, str):
                raise ValueError(f"{name} must be a string"
                                 + (f", one of {choices}" if choices else "") + f", got {value!r}")
            if choices is not None and value not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {value!r}")
        return value

    @classmethod
    def choices(cls, name: str) -> tuple[str, ...] | None:
        """The values the setting `name` accepts, if it has a fixed set."""
        choices = cls._field(name).metadata.get("choices")
        return _deferred_choices()[name] if choices == _DEFERRED else choices

    @classmethod
    def numbers(cls, name: str) -> Range | None:
        """The `Range` of numbers the setting `name` accepts, if it is numeric."""
        return cls._field(name).metadata.get("numbers")

    @classmethod
    def applies(cls, name: str, policy: str) -> bool:
        """Whether the setting `name` changes anything in training the policy `policy`."""
        policies = cls._field(name).metadata.get("policies")
        return policies is None or policy in policies

    @classmethod
    def _field(cls, name: str) -> dataclasses.Field:
        for field in dataclasses.fields(cls):
            if field.name == name:
                return field
        raise ValueError(f"unknown training setting {name!r}")

    def summary(self, width: int = 100) -> str:
        """The settings that apply to this config's policy, as a table of name-value columns
        (as many as fit in `width` characters), for the start of a run."""
        items = [(f.name, "-" if getattr(self, f.name) is None else str(getattr(self, f.name)))
                 for f in dataclasses.fields(self)
                 if f.name != "policy" and self.applies(f.name, self.policy)]
        for columns in range(4, 0, -1):
            rows = [items[i:i + columns] for i in range(0, len(items), columns)]
            widths = [(max(len(row[j][0]) for row in rows if j < len(row)),
                       max(len(row[j][1]) for row in rows if j < len(row)))
                      for j in range(columns)]
            if sum(a + b + 5 for a, b in widths) <= width or columns == 1:
                break
        return "\n".join("  " + "   ".join(f"{name:<{widths[j][0]}}  {value:<{widths[j][1]}}"
                                           for j, (name, value) in enumerate(row)).rstrip()
                          for row in rows)

    def epsilon(self, episode: int) -> float:
        """Linear decay from epsilon_start to epsilon_end over epsilon_decay episodes."""
        if episode >= self.epsilon_decay:
            return self.epsilon_end
        return self.epsilon_start + (self.epsilon_end - self.epsilon_start) * (
            episode / self.epsilon_decay)

    def task_kwargs(self) -> dict:
        return {"human_num": self.human_num, "robot_visible": self.robot_visible,
                "dynamics": self.dynamics, "reward": self.reward}

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def save(self, path) -> None:
        atomic.write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def from_dict(cls, data: dict, source: str = "config") -> TrainConfig:
        """A config from a dict of settings (any subset of the fields).

        Raises:
            ValueError: naming the setting, for a bad value, or `source` and the setting, for
                an unknown one.
        """
        cls._check_known(data, source)
        return cls(**data)

    @classmethod
    def _check_known(cls, data: dict, source: str) -> None:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{source}: unknown training setting(s) {unknown}")

    @classmethod
    def from_file(cls, path) -> TrainConfig:
        """Reads a TOML or JSON file of settings (any subset of the fields)."""
        return cls.from_dict(cls.read_settings(path), source=str(path))

    @classmethod
    def read_settings(cls, path) -> dict:
        """The settings a TOML or JSON file names (unresolved: the policy's defaults are
        filled in only when a config is built), checked to be known fields."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"config file {str(path)!r} does not exist")
        text = files.read_text(path, "config file")  # names the file if not UTF-8
        try:
            data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
        except (tomllib.TOMLDecodeError, json.JSONDecodeError, RecursionError) as error:
            reason = "nested too deeply" if isinstance(error, RecursionError) else error
            raise ValueError(f"config file {str(path)!r} is malformed: {reason}") from None
        if not isinstance(data, dict):
            raise ValueError(f"config file {str(path)!r} does not hold a table of settings")
        cls._check_known(data, str(path))
        fields = {f.name: f for f in dataclasses.fields(cls)}
        try:
            return {name: cls._checked(fields[name], value) for name, value in data.items()}
        except ValueError as error:
            raise ValueError(f"config file {str(path)!r}: {error}") from None
