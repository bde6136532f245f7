"""A training run: ORCA demonstrations -> imitation -> TD value learning, resumable.

The run folder (`scr_mj.run_folder`) holds ``config.json``, ``checkpoint.pt`` (policy, target
network, optimiser, generators, counters), ``memory_<pushes>.npz`` (the replay memory the
checkpoint names), ``log.csv`` (one row per imitation epoch and per RL episode), ``val.csv``
(validations) and, at the end, ``policy.pt`` and ``curves.csv``. Files are written
atomically; a run killed at any moment resumes (``resume=True``) from its last checkpoint and
loses at most one checkpoint interval. Every file is checked when it is read back (integrity
hash and finite weights of the checkpoint, the memory's arrays, the logs' rows, which must be
those the checkpoint follows), and a run stops at the first non-finite loss or weight
(`TrainingStopped`) without writing anything after it, so its last checkpoint stays good.

Schedule (CrowdNav's; docs/policies.md, "Training"): the ORCA robot (safety space 0.15) plays
`il_episodes` train cases (0, 1, ...); successes and collisions are stored with their
Monte-Carlo returns; `il_epochs` shuffled epochs of SGD (lr 0.01); the target network copies the
result. Then `episodes` RL episodes on the next train cases: epsilon-greedy (0.5 -> 0.1 over
4000 episodes), transitions of non-timeout episodes stored, `batches_per_episode` SGD steps
(lr 1e-3) on uniform batches, the target network updated every `target_update` episodes,
validation on the val cases every `val_every` episodes.
"""

from __future__ import annotations

import csv
import io
import json
import random
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from scr_mj import atomic, run_folder, state
from scr_mj.checkpoints import load_torch, non_finite, save_torch
from scr_mj.empowerment import EmpowermentConfig, EmpowermentLearner
from scr_mj.evaluation import metrics, run_episode, run_episodes
from scr_mj.evaluation.records import EpisodeRecord
from scr_mj.policies import make_policy
from scr_mj.policies.scr import ScrPolicy
from scr_mj.policies.value import VALUE_POLICIES, ValuePolicy
from scr_mj.tasks import load
from scr_mj.training.config import TrainConfig
from scr_mj.training.curves import write_curves
from scr_mj.training.learner import NonFiniteLoss, ValueLearner
from scr_mj.training.memory import ReplayMemory
from scr_mj.training.scr import ScrLearner

#: Settings a resumed run may change (e.g. to train for more episodes).
RESUMABLE_CHANGES = frozenset({"episodes", "workers", "torch_threads", "checkpoint_every",
                               "val_every", "val_episodes"})
LOG_FIELDS = run_folder.LOG_FIELDS
VAL_FIELDS = run_folder.VAL_FIELDS


class TrainingStopped(ValueError):
    """Training met a NaN or infinite loss or weight and stopped; the message says where and
    which checkpoint is the last good one. (A ValueError, as the command line reports those
    in one line and exits non-zero.)"""


def seed_everything(seed: int) -> None:
    """The one seeding entry point: python, numpy's global generator and torch."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def transitions(records: list[EpisodeRecord], max_humans: int, gamma: float,
                keep_timeouts: bool, imitation: bool) -> dict[str, np.ndarray]:
    """Replay-memory arrays of the steps of `records` (timeouts dropped unless kept).

    Imitation transitions carry their Monte-Carlo return as a fixed target; RL transitions
    are flagged to bootstrap. A scene's static obstacles follow its humans as humans standing
    still (px, py, 0, 0, radius), as the value policies see them (`max_humans` counts both).
    """
    parts: dict[str, list] = {}
    for r in records:
        if r.outcome == "timeout" and not keep_timeouts:
            continue
        steps = r.num_steps
        if steps == 0:
            continue
        humans = np.zeros((steps + 1, max_humans, 5), np.float32)
        h = r.human_states.shape[1]
        humans[:, :h] = r.human_states
        standing = state.standing_humans(np.zeros((0, 3)) if r.obstacles is None
                                         else r.obstacles)
        humans[:, h:h + len(standing)] = standing
        mask = np.zeros((steps + 1, max_humans), bool)
        mask[:, :h + len(standing)] = True
        discount = gamma ** (r.dt * r.robot_v_pref)
        done = np.zeros(steps, bool)
        done[-1] = r.outcome in ("success", "collision")
        returns = np.zeros(steps, np.float32)
        acc = 0.0
        for t in range(steps - 1, -1, -1):
            acc = r.rewards[t] + discount * acc
            returns[t] = acc
        fields = dict(robot=r.robot_states[:-1], humans=humans[:-1], mask=mask[:-1],
                      next_robot=r.robot_states[1:], next_humans=humans[1:],
                      next_mask=mask[1:], reward=r.rewards, done=done,
                      discount=np.full(steps, discount, np.float32),
                      target=returns if imitation else np.zeros(steps, np.float32),
                      bootstrap=np.full(steps, not imitation))
        for k, v in fields.items():
            parts.setdefault(k, []).append(np.asarray(v))
    return {k: np.concatenate(v) for k, v in parts.items()}


class TrainingRun:
    """One training run in a folder (see the module docstring)."""

    def __init__(self, config: TrainConfig, out_dir, progress: bool = True):
        self.config = config
        self.out = Path(out_dir)
        self.progress = progress
        c = config
        base = VALUE_POLICIES[c.policy]
        value_config = type(base)(**{**base.__dict__, "with_om": c.with_om or base.with_om})
        seed_everything(c.seed)
        torch.set_num_threads(c.torch_threads)
        if c.policy == "scr":
            self.policy = ScrPolicy(c.policy, value_config, seed=c.seed + 1,
                                    empowerment_config=EmpowermentConfig.preset(c.empowerment))
        else:
            self.policy = ValuePolicy(c.policy, value_config, seed=c.seed + 1)
        self.env = load(c.task, task_kwargs={**c.task_kwargs(), "phase": "train", "case": 0})
        if self.env.task.max_obstacles and c.policy == "scr":
            raise ValueError(f"task {c.task!r} has static obstacles: SCR does not train on "
                             f"them (its empowerment is the humans'; the other policies do)")
        # Rows per state: the humans, then the obstacles as humans standing still.
        self.max_humans = self.env.task.max_humans + self.env.task.max_obstacles
        self.memory = ReplayMemory(c.capacity, self.max_humans, self.policy.features_np)
        self.sample_rng = np.random.default_rng(c.seed + 2)
        if c.policy == "scr":
            self.learner = ScrLearner(
                self.policy.net, self.memory, self.sample_rng, c.batch_size,
                EmpowermentLearner(self.policy.empowerment.config, self.policy.empowerment,
                                   precision=c.empowerment_precision),
                blend=c.scr_blend, beta=c.scr_beta, empowerment_every=c.empowerment_every,
                bonus=c.scr_bonus, bonus_refresh=c.bonus_refresh)
        else:
            self.learner = ValueLearner(self.policy.net, self.memory, self.sample_rng,
                                        c.batch_size)
        self.stage = "il"  # il -> rl -> done
        self.il_epoch = 0
        self.episode = 0
        self.saved_at: str | None = None  # where the last checkpoint written or read stands
        self.start_time = time.time()
        self.elapsed_before = 0.0

    # -- files ------------------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> Path:
        return self.out / run_folder.CHECKPOINT_NAME

    def _elapsed(self) -> float:
        return self.elapsed_before + time.time() - self.start_time

    def _memory_path(self, pushes: int) -> Path:
        return run_folder.memory_path(self.out, pushes)

    def _position(self) -> str:
        if self.stage == "il":
            return f"imitation epoch {self.il_epoch}"
        return f"RL episode {self.episode}"

    def save_checkpoint(self) -> None:
        # The memory goes to a file named by its push count, written before the checkpoint
        # that names it, so a run killed between the two still pairs them correctly; the
        # memory is unchanged during imitation epochs and is then not written again.
        memory_path = self._memory_path(self.memory.pushes)
        if not memory_path.is_file():
            self.memory.save(memory_path)
        save_torch(self.checkpoint_path, {
            "format": run_folder.TRAIN_CHECKPOINT_FORMAT, "config": self.config.to_dict(),
            "stage": self.stage, "il_epoch": self.il_epoch, "episode": self.episode,
            "memory_size": len(self.memory), "memory_file": memory_path.name,
            "elapsed_s": self._elapsed(),
            "policy": self.policy.checkpoint(), "learner": self.learner.state_dict(),
            "rng": {"explore": json.dumps(self.policy.rng.bit_generator.state),
                    "sample": json.dumps(self.sample_rng.bit_generator.state),
                    "torch": torch.get_rng_state(),
                    "numpy": json.dumps(_np_global_state()),
                    "python": json.dumps(random.getstate())},
        })
        self.saved_at = self._position()
        for old in [*self.out.glob("memory_*.npz"), self.out / "memory.npz"]:
            if old != memory_path and old.is_file():
                old.unlink()

    def load_checkpoint(self) -> None:
        path = self.checkpoint_path
        data = load_torch(path)
        if not isinstance(data, dict) or data.get("format") != run_folder.TRAIN_CHECKPOINT_FORMAT:
            raise ValueError(f"{path}: not an scr_mj training checkpoint")
        try:
            self._restore(data, path)
        except (KeyError, TypeError, AttributeError, json.JSONDecodeError) as error:
            raise ValueError(f"{path}: an incomplete or malformed training checkpoint "
                             f"({type(error).__name__}: {error})") from None
        self.saved_at = self._position()
        self._truncate_log()

    def _restore(self, data: dict, path: Path) -> None:
        """Sets the run's state from a training checkpoint's `data` (read from `path`)."""
        # A setting added after the run was written counts as its default then.
        defaults = TrainConfig(policy=self.config.policy).to_dict()
        saved = {**{k: defaults[k] for k in defaults if k not in data["config"]},
                 **data["config"]}
        diff = {k: (v, saved.get(k)) for k, v in self.config.to_dict().items()
                if saved.get(k) != v and k not in RESUMABLE_CHANGES}
        if diff:
            raise ValueError(f"{path}: was written with other settings (now, then): {diff}")
        policy = ValuePolicy.from_checkpoint(data["policy"], source=str(path),
                                             name=self.config.policy)
        self.policy.net.load_state_dict(policy.net.state_dict())
        if hasattr(policy, "empowerment"):  # the learner owns the same network objects
            self.policy.empowerment.load_state_dict(policy.empowerment.state_dict())
        try:
            self.learner.load_state_dict(data["learner"])
        except (KeyError, RuntimeError, ValueError) as error:
            raise ValueError(f"{path}: bad optimiser/target state: {error}") from None
        memory_path = self.out / data.get("memory_file", "memory.npz")
        if memory_path.is_file():
            self.memory.load(memory_path)
            # Named memory_<pushes>.npz (the first runs wrote memory.npz: count from 0).
            self.memory.pushes = run_folder.memory_pushes(memory_path)
            if len(self.memory) != data["memory_size"]:
                raise ValueError(f"{memory_path}: holds {len(self.memory)} transitions, the "
                                 f"checkpoint expects {data['memory_size']}")
        elif data["memory_size"] and data["stage"] == "il":
            # A checkpoint carried without its memory (e.g. committed to the repository) in
            # the middle of imitation: the memory then holds just the demonstrations, which
            # `_imitation` draws again (the same episodes, so the same memory).
            print(f"note: {memory_path} missing; drawing the demonstrations again")
        elif data["memory_size"]:
            # The same in RL: training goes on with an empty memory that refills from the
            # next episodes.
            print(f"note: {memory_path} missing; continuing with an empty replay memory")
        self.stage, self.il_epoch, self.episode = data["stage"], data["il_epoch"], data["episode"]
        self.elapsed_before = data.get("elapsed_s", 0.0)
        self.start_time = time.time()
        rng = data["rng"]
        self.policy.rng.bit_generator.state = json.loads(rng["explore"])
        self.sample_rng.bit_generator.state = json.loads(rng["sample"])
        torch.set_rng_state(rng["torch"])
        _set_np_global_state(json.loads(rng["numpy"]))
        random.setstate(_tuplify(json.loads(rng["python"])))

    def _truncate_log(self) -> None:
        """Drops log rows written after the checkpoint (they will be written again), after
        checking that the log holds every row before it.

        A half-written last line (the run was killed while appending it) is one of the rows
        after the checkpoint, as a row is appended before the checkpoint that follows it: it
        is dropped with a note. Any other malformed line, or a log that lacks rows the
        checkpoint follows (truncated or emptied), is refused.
        """
        path = self.out / run_folder.LOG_NAME
        if path.is_file():
            if not path.read_bytes().endswith(b"\n") and path.stat().st_size:
                print(f"note: {path}: dropping its half-written last line (from after the "
                      "checkpoint: it is written again)")
            rows = run_folder.read_log(path)
            keep = [r for r in rows
                    if (r["stage"] == "il" and int(r["index"]) < self.il_epoch)
                    or (r["stage"] == "rl" and int(r["index"]) < self.episode)]
            expected = ([("il", i) for i in range(self.il_epoch)]
                        + [("rl", i) for i in range(self.episode)])
            if [(r["stage"], int(r["index"])) for r in keep] != expected:
                raise ValueError(
                    f"training log {str(path)!r} lacks rows from before the checkpoint "
                    f"({self.saved_at}): it is truncated or corrupt (move it away to resume "
                    "without it)")
            self._write_csv(path, LOG_FIELDS, keep)
        val = self.out / run_folder.VAL_NAME
        rows = [r for r in (run_folder.read_validations(val) if val.is_file() else [])
                if int(r["episode"]) <= self.episode]
        # A validation's row is appended before its weights are saved: weights up to the
        # checkpoint without their row mean the log lost rows.
        kept = {int(r["episode"]) for r in rows}
        lost = sorted(e for e in map(run_folder.validated_episode,
                                     (self.out / run_folder.VALIDATED_DIR).glob("*.pt"))
                      if e is not None and e <= self.episode and e not in kept)
        if lost:
            raise ValueError(f"validation log {str(val)!r} lacks the rows of the validations "
                             f"at RL episodes {lost} (their weights are in "
                             f"{run_folder.VALIDATED_DIR}/): it is missing, truncated or "
                             "corrupt")
        if val.is_file():
            self._write_csv(val, VAL_FIELDS, rows)

    @staticmethod
    def _write_csv(path, fields, rows) -> None:
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
        atomic.write_text(path, buffer.getvalue())

    def _append(self, name: str, fields, row: dict) -> None:
        path = self.out / name
        new = not path.is_file()
        with open(path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            if new:
                writer.writeheader()
            writer.writerow(row)

    # -- stages -----------------------------------------------------------------------------
    def _demonstrations(self) -> None:
        c = self.config
        demonstrator = make_policy("orca", safety_space=c.il_safety_space)
        records = run_episodes(c.task, demonstrator, range(c.il_episodes),
                               task_kwargs={**c.task_kwargs(), "phase": "train"},
                               workers=c.workers, human_time=False, progress=self.progress)
        self.memory.push(**transitions(records, self.max_humans, self.policy.value_config.gamma,
                                       c.keep_timeouts, imitation=True))
        outcomes = [r.outcome for r in records]
        print(f"demonstrations: {len(records)} episodes, {outcomes.count('success')} "
              f"successes, {len(self.memory)} transitions")

    def _imitation(self) -> None:
        c = self.config
        if self.il_epoch < c.il_epochs and len(self.memory) == 0 and c.il_episodes:
            self._demonstrations()  # (again, for a run resumed without its memory file)
        if self.il_epoch < c.il_epochs and len(self.memory) and (
                self.il_epoch == 0 or self.learner.optimizer is None):
            # One optimiser for the whole imitation: a run resumed midway goes on with the
            # checkpoint's (its momentum included), as the uninterrupted run does.
            self.learner.set_learning_rate(c.il_lr)
        bar = tqdm(total=c.il_epochs, initial=self.il_epoch, disable=not self.progress,
                   desc="imitation", unit="epoch")
        while self.il_epoch < c.il_epochs and len(self.memory):
            where = f"imitation epoch {self.il_epoch}"
            try:
                loss = self.learner.epoch()
            except NonFiniteLoss as error:
                raise self._stopped(where, error) from None
            self._check_weights(where)
            self._append(run_folder.LOG_NAME, LOG_FIELDS, dict(
                stage="il", index=self.il_epoch, epsilon="", outcome="", nav_time="",
                **{"return": ""}, loss=loss, memory=len(self.memory),
                elapsed_s=round(self._elapsed(), 2)))
            self.il_epoch += 1
            bar.update()
            self.save_checkpoint()
        bar.close()
        self.learner.update_target()
        self.stage = "rl"
        self.save_checkpoint()

    def _rl(self) -> None:
        c = self.config
        if self._fresh_rl_optimizer():
            self.learner.set_learning_rate(c.rl_lr)
        bar = tqdm(total=c.episodes, initial=self.episode, disable=not self.progress,
                   desc="rl", unit="episode")
        while self.episode < c.episodes:
            epsilon = c.epsilon(self.episode)
            self.policy.epsilon, self.policy.exploring = epsilon, True
            record = run_episode(self.env, self.policy, case=c.il_episodes + self.episode,
                                 human_time=False)
            self.policy.exploring = False
            arrays = transitions([record], self.max_humans, self.policy.value_config.gamma,
                                 c.keep_timeouts, imitation=False)
            if arrays:
                if c.td_targets == "frozen":
                    arrays = self._freeze_targets(arrays)
                self.memory.push(**arrays)
            where = f"RL episode {self.episode}"
            try:
                loss = (self.learner.optimize(c.batches_per_episode) if len(self.memory)
                        else np.nan)  # NaN: no update yet (an empty memory)
            except NonFiniteLoss as error:
                raise self._stopped(where, error) from None
            self._check_weights(where)
            self.episode += 1
            if self.episode % c.target_update == 0:
                self.learner.update_target()
            self._append(run_folder.LOG_NAME, LOG_FIELDS, dict(
                stage="rl", index=self.episode - 1, epsilon=round(epsilon, 4),
                outcome=record.outcome, nav_time=record.nav_time,
                **{"return": round(metrics.discounted_return(record), 5)}, loss=loss,
                memory=len(self.memory), elapsed_s=round(self._elapsed(), 2)))
            if c.val_every and self.episode % c.val_every == 0:
                self.validate()
            if self.episode % c.checkpoint_every == 0 or self.episode == c.episodes:
                self.save_checkpoint()
            bar.update()
        bar.close()

    def _stopped(self, where: str, what) -> TrainingStopped:
        if self.saved_at is None:
            kept = "no checkpoint had been written yet"
        else:
            kept = f"the last good checkpoint is {self.checkpoint_path} ({self.saved_at})"
        return TrainingStopped(f"training stopped at {where}: {what}; nothing from that step "
                               f"on was saved: {kept}")

    def _check_weights(self, where: str) -> None:
        """TrainingStopped when a network being trained has a NaN or infinite weight."""
        for name, net in self.learner.networks().items():
            found = non_finite(net.state_dict())
            if found:
                key, bad, size = found[0]
                raise self._stopped(where, f"the {name} has NaN or infinite weights ({key}: "
                                           f"{bad} of {size} values)")

    def _fresh_rl_optimizer(self) -> bool:
        opt = self.learner.optimizer
        return opt is None or opt.param_groups[0]["lr"] != self.config.rl_lr

    def _freeze_targets(self, arrays):
        """CrowdNav's TD targets: r + discount * V_target(s') computed now, stored fixed."""
        x, m = self.policy.features(arrays["next_robot"], arrays["next_humans"],
                                    arrays["next_mask"])
        v = self.learner.target_net.infer(x, m).numpy()
        arrays = dict(arrays)
        arrays["target"] = (arrays["reward"] + arrays["discount"] * v * ~arrays["done"]).astype(
            np.float32)
        arrays["bootstrap"] = np.zeros_like(arrays["bootstrap"])
        return arrays

    def validate(self) -> dict:
        c = self.config
        records = run_episodes(c.task, self.policy, range(c.val_episodes),
                               task_kwargs={**c.task_kwargs(), "phase": "val"},
                               workers=c.workers, human_time=False)
        s = metrics.summarize(records, n_boot=1)
        row = {"episode": self.episode, **{k: round(s[k]["mean"], 4)
                                           if s[k]["mean"] == s[k]["mean"] else ""
                                           for k in VAL_FIELDS[1:]}}
        self._append(run_folder.VAL_NAME, VAL_FIELDS, row)
        # The weights each validation saw, to ship the best-validated ones if a run's last
        # episodes do worse.
        weights = run_folder.validated_weights(self.out, self.episode)
        weights.parent.mkdir(exist_ok=True)
        self.policy.save(weights)
        return row

    def run(self, resume: bool = False) -> ValuePolicy:
        self.out.mkdir(parents=True, exist_ok=True)
        config_path = self.out / run_folder.CONFIG_NAME
        # Temporary files of atomic writes a killed run left behind (scr_mj.atomic).
        for folder in (self.out, self.out / run_folder.VALIDATED_DIR):
            for stale in folder.glob(".*.tmp"):
                stale.unlink()
        if self.checkpoint_path.is_file():
            if not resume:
                raise ValueError(f"{self.out} already holds a run; pass --resume to continue it "
                                 "or choose another --out")
            self.load_checkpoint()
            if self.stage == "done" and self.episode < self.config.episodes:
                self.stage = "rl"  # more episodes asked for: go on
            print(f"resumed at stage {self.stage}, imitation epoch {self.il_epoch}, "
                  f"RL episode {self.episode}")
        else:
            self._restart_unsaved()
        self.config.save(config_path)
        if self.stage == "il":
            self._imitation()
        if self.stage == "rl":
            self._rl()
            self.stage = "done"
            self.save_checkpoint()
        self.policy.save(self.out / run_folder.POLICY_NAME)
        if (self.out / run_folder.LOG_NAME).is_file():
            write_curves(self.out / run_folder.LOG_NAME)
        return self.policy

    def _restart_unsaved(self) -> None:
        """Starts again a run killed before its first checkpoint, which is written after the
        first imitation epoch: its log then holds at most that epoch's row. A log of more
        rows without a checkpoint is another run's: refused."""
        log = self.out / run_folder.LOG_NAME
        if not log.is_file():
            return
        rows = run_folder.read_log(log)
        if [(r["stage"], r["index"]) for r in rows] not in ([], [("il", "0")]):
            raise ValueError(f"{self.out} holds a training log of {len(rows)} rows but no "
                             f"{run_folder.CHECKPOINT_NAME}: nothing to resume; choose "
                             "another --out")
        print(f"note: {self.out} holds a run stopped before its first checkpoint: starting "
              "it again")
        log.unlink()


def _np_global_state():
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return [name, keys.tolist(), int(pos), int(has_gauss), float(cached)]


def _set_np_global_state(state):
    name, keys, pos, has_gauss, cached = state
    np.random.set_state((name, np.array(keys, dtype=np.uint32), pos, has_gauss, cached))


def _tuplify(value):
    return tuple(_tuplify(v) for v in value) if isinstance(value, list) else value


def train(config: TrainConfig, out_dir, resume: bool = False, progress: bool = True):
    """Runs (or resumes) a training run; returns the trained policy."""
    return TrainingRun(config, out_dir, progress=progress).run(resume=resume)
