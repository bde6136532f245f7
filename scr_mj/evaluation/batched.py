"""Evaluation on the batched simulator: N scenes played at once, the single runner's records.

`run_batched` (reached through ``run_episodes(..., batch=N)``) plays a list of cases on a
`scr_mj.batch.Batch` of N scenes. Every scene plays one case after another; each control step,
the policy acts on all the scenes with an episode under way in one `Policy.act_batch` call
(for a value policy: one look-ahead of every scene's candidates and one network pass), and
the batch steps them together. Each episode's `EpisodeRecord` is the one the single runner
(`scr_mj.evaluation.runner.run_episode`) makes for the same case, field for field and bit for
bit: scene i of a batch plays what the single task plays for the same case and actions, and
a batched act decides what `act` decides for each scene alone.

The batch starts a scene's next case the moment its episode ends, so what the single runner
does after the last step happens in a single env: the human-time continuation after a success
(the humans walk on until they reach their goals) and the humans' arrival times of that last
step. Only an episode in which some human had not arrived before its last step needs it; it is
replayed there from its recorded actions (checked to end in the same observation) and
finished as the single runner finishes it. See docs/batch.md, "Evaluation on the batch".
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import queue
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np
import torch
from tqdm import tqdm

from scr_mj import validation
from scr_mj.batch import EVENTS, Batch
from scr_mj.evaluation.errors import WorkerDied
from scr_mj.evaluation.records import EpisodeRecord, EpisodeRecorder
from scr_mj.policies import Policy
from scr_mj.policies.base import BatchEnv, act_scenes
from scr_mj.tasks import load


def check_batch(batch) -> int:
    """`batch` (scenes played at once) as an int.

    Raises:
        ValueError: naming `batch` if it is not an int >= 1.
    """
    if isinstance(batch, (bool, np.bool_)) or not isinstance(batch, (int, np.integer)):
        raise ValueError(f"batch must be an int >= 1 (scenes played at once), got {batch!r}")
    if batch < 1:
        raise ValueError(f"batch must be >= 1 (scenes played at once), got {batch!r}")
    return int(batch)


def batchable(policy: Policy) -> bool:
    """Whether `policy` can play the scenes of a batch together: it keeps no state between
    steps of an episode (it does not override `Policy.reset`), which N scenes could not
    share."""
    return type(policy).reset is Policy.reset


@dataclasses.dataclass
class _Timestep:
    """What `EpisodeRecorder.add` reads of a dm_control time step."""

    observation: dict
    reward: float


@dataclasses.dataclass
class _StepInfo:
    """What `EpisodeRecorder.add` reads of the task's step info."""

    event: str
    min_distance: float
    obstacle_distance: float


class _Case:
    """What `EpisodeRecorder` reads of an env: the case and the control timestep."""

    def __init__(self, case: int, dt: float):
        self.task = self
        self.case = case
        self._dt = dt

    def control_timestep(self) -> float:
        return self._dt


class _Episode:
    """A scene's episode under way: the position of its case in the list and its record."""

    def __init__(self, position: int, case: int, dt: float, first_observation: dict):
        self.position = position
        self.case = case
        self.mask = first_observation["human_mask"].copy()
        self.recorder = EpisodeRecorder(_Case(case, dt), first_observation)
        self.actions: list[np.ndarray] = []


def _row(observation: dict, scene: int) -> dict:
    return {key: value[scene] for key, value in observation.items()}


def run_batched(task_name: str, policy: Policy, cases: Sequence[int], *, batch: int,
                task_kwargs: dict | None = None, human_time: bool = True,
                human_time_cap: float, progress: bool = False, workers: int = 1,
                threads: int = 0) -> list[EpisodeRecord]:
    """Plays `policy` on `cases` of a task, `batch` scenes at once, and returns the records
    the single runner returns (same order, same values).

    Args:
        task_name, cases, task_kwargs, human_time, human_time_cap, progress: as for
            `scr_mj.evaluation.run_episodes`.
        policy: a policy that `batchable` accepts (copied into each worker process).
        batch: scenes played at once by each process (at most its number of cases).
        workers: processes, each playing a contiguous share of the cases on a batch of its
            own with one thread for everything (torch, physics, crowd); 1: this process.
        threads: with one process, the threads of the batch's physics (0: all CPUs).

    Raises:
        ValueError: on a bad `batch` or `workers`, a policy that keeps episode state, or the
            arguments `scr_mj.batch.Batch` refuses.
        RuntimeError: if a replayed episode does not end as the batch's did (the batch's
            exactness broken).
        scr_mj.batch.ScenePhysicsError: if a scene's physics went wrong.
    """
    batch = check_batch(batch)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    if not batchable(policy):
        raise ValueError(f"policy {policy.name!r} keeps episode state (it overrides reset), "
                         "which the scenes of a batch cannot share; evaluate it without batch")
    human_time_cap = validation.real("human_time_cap", human_time_cap, minimum=0.0)
    cases = [int(c) for c in cases]
    task_kwargs = dict(task_kwargs or {})
    settings = dict(batch=batch, task_kwargs=task_kwargs, human_time=human_time,
                    human_time_cap=human_time_cap)
    workers = min(workers, len(cases), os.cpu_count() or 1)
    bar = tqdm(total=len(cases), disable=not progress, unit="episode", desc=policy.name)
    try:
        if workers > 1:
            return _run_parts(task_name, policy, cases, workers, settings, bar.update)
        return _play(task_name, policy, cases, threads=threads, on_episode=bar.update,
                     **settings)
    finally:
        bar.close()


# Worker-process state: the task, the policy and the settings, given once.
_WORKER: dict = {}


def _init_worker(task_name, policy, settings, ticks):
    torch.set_num_threads(1)  # the processes are the parallelism
    _WORKER.update(task_name=task_name, policy=policy, settings=settings, ticks=ticks)


def _play_part(part: list[int]) -> list[EpisodeRecord]:
    w = _WORKER
    return _play(w["task_name"], w["policy"], part, threads=1,
                 on_episode=lambda: w["ticks"].put(1), **w["settings"])


def _run_parts(task_name, policy, cases, workers, settings, on_episode) -> list[EpisodeRecord]:
    """The cases split into `workers` contiguous parts, each played by a process of its
    own; the records in case order."""
    bounds = np.linspace(0, len(cases), workers + 1).astype(int)
    parts = [cases[lo:hi] for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
    context = multiprocessing.get_context("fork")
    ticks = context.Queue()
    # An executor, not a multiprocessing.Pool: a Pool replaces a worker that dies (killed,
    # out of memory) and waits for ever for its part; the executor breaks and says so.
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                             initargs=(task_name, policy, settings, ticks)) as pool:
        futures = [pool.submit(_play_part, part) for part in parts]
        done = 0
        while done < len(cases) and not all(f.done() for f in futures):
            try:
                ticks.get(timeout=0.2)
            except queue.Empty:
                continue
            done += 1
            on_episode()
        try:
            records = [record for future in futures for record in future.result()]
        except BrokenProcessPool:
            shown = "; ".join(f"cases {part[0]}..{part[-1]}" for part, future
                              in zip(parts, futures, strict=True) if part
                              and future.exception() is not None)
            raise WorkerDied(f"evaluation stopped: a worker process died while playing its "
                             f"part of the batched evaluation ({shown}); no records are "
                             f"returned") from None
    for _ in range(len(cases) - done):
        on_episode()
    return records


def _play(task_name: str, policy: Policy, cases: list[int], *, batch: int, task_kwargs: dict,
          human_time: bool, human_time_cap: float, threads: int,
          on_episode) -> list[EpisodeRecord]:
    """`run_batched` in this process: one batch of up to `batch` scenes."""
    records: list[EpisodeRecord | None] = [None] * len(cases)
    if not cases:
        return []
    n = min(batch, len(cases))
    env = load(task_name, task_kwargs=task_kwargs)  # the replays, and the task's own clip
    env.task.set_next_case(cases[0])
    env.reset()
    dt = env.control_timestep()
    sim = Batch(task_name, n, task_kwargs=task_kwargs, threads=threads, cases=cases[:n])
    view = BatchEnv(sim, dt)
    observation = sim.reset()
    episodes: list[_Episode | None] = [
        _Episode(i, cases[i], dt, _row(observation, i)) for i in range(n)]
    upcoming: list[int | None] = [None] * n  # the position each scene plays next
    position = n
    for scene in range(n):
        if position < len(cases):
            upcoming[scene] = position
            sim.set_next_case(scene, cases[position])
            position += 1
    while True:
        active = [i for i, e in enumerate(episodes) if e is not None]
        if not active:
            break
        actions = np.zeros((n, 2))  # scenes without an episode of the list stand still
        chosen = act_scenes(policy, observation, view, active)
        for row, scene in enumerate(active):
            actions[scene] = env.task.robot_action(chosen[row])  # as the single runner clips
        arrivals_before = sim.human_arrival_times
        step = sim.step(actions)
        for scene in active:
            episode = episodes[scene]
            last = bool(step.last[scene])
            after = _row(step.final_observation if last else step.observation, scene)
            episode.actions.append(actions[scene].copy())
            episode.recorder.add(
                actions[scene], _Timestep(after, step.reward[scene]),
                _StepInfo(EVENTS[step.event[scene]], step.min_distance[scene],
                          step.obstacle_distance[scene]))
            if not last:
                continue
            records[episode.position] = _finish(
                env, episode, EVENTS[step.event[scene]], arrivals_before[scene], after,
                human_time, human_time_cap)
            on_episode()
            following = upcoming[scene]
            episodes[scene] = None if following is None else _Episode(
                following, cases[following], dt, _row(step.observation, scene))
            upcoming[scene] = None
            if following is not None and position < len(cases):
                upcoming[scene] = position
                sim.set_next_case(scene, cases[position])
                position += 1
        observation = step.observation
    return records


def _finish(env, episode: _Episode, event: str, arrivals_before: np.ndarray,
            last_observation: dict, human_time: bool, human_time_cap: float) -> EpisodeRecord:
    """The episode's record, as `run_episode` finishes it: its outcome, and the humans'
    arrival times after the last step (or the continuation after a success)."""
    outcome = event if event in ("success", "collision") else "timeout"
    continued = human_time and outcome == "success"
    mask = episode.mask
    if not np.isnan(arrivals_before[mask]).any():
        # Every human had arrived before the last step: neither that step nor a
        # continuation can change a first arrival.
        arrivals = arrivals_before
    else:
        arrivals = _replay(env, episode, last_observation, continued, human_time_cap)
    return episode.recorder.finish(outcome, arrivals[mask], continued)


def _replay(env, episode: _Episode, last_observation: dict, continued: bool,
            human_time_cap: float) -> np.ndarray:
    """Plays the episode again in the single env from its recorded actions, then as
    `run_episode` does after it: the humans' arrival times (H,) after the continuation
    (`continued`) or after the last step."""
    task = env.task
    task.set_next_case(episode.case)
    timestep = env.reset()
    for k, action in enumerate(episode.actions):
        if timestep.last():
            break
        timestep = env.step(action)
        if timestep.last() != (k == len(episode.actions) - 1):
            break
    observation = timestep.observation
    if not (timestep.last() and all(np.array_equal(observation[key], last_observation[key])
                                    for key in ("robot", "humans", "time"))):
        raise RuntimeError(
            f"case {episode.case}: the single task replaying the batch's {len(episode.actions)} "
            f"actions did not end in the batch's last observation (the batch is not exact)")
    if continued:
        return task.run_humans_to_goals(env.physics, human_time_cap)
    return task.human_arrival_times.copy()
