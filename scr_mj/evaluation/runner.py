"""Runs a policy on a list of cases, serially or over worker processes, into episode records.

Each case is played from a fresh reset of its seeded scene and the policy is reset at every
episode, so an episode depends only on (task, policy, case): a parallel run gives exactly the
records of a serial one, in case order. A worker process that dies (killed, out of memory)
stops the run at once with `WorkerDied`, naming the case it was playing: no records are
returned, so no result file is written from a partial run.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import signal
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

import torch
from tqdm import tqdm

from scr_mj import scenes
from scr_mj.evaluation import batched
from scr_mj.evaluation.errors import WorkerDied
from scr_mj.evaluation.records import EpisodeRecord, EpisodeRecorder
from scr_mj.policies import Policy
from scr_mj.tasks import load

#: Cap of the human-time continuation, seconds from the episode start (the SCR code's loop
#: has none; docs/evaluation.md, "Metrics").
HUMAN_TIME_CAP = 1000.0


def run_episode(env, policy: Policy, case: int | None = None, human_time: bool = True,
                human_time_cap: float = HUMAN_TIME_CAP, on_step=None) -> EpisodeRecord:
    """Plays one episode of `env` (case `case` of its phase, if given) with `policy`.

    After a success the humans are simulated on until they all reach their goals (at most
    `human_time_cap` seconds from the start) for the human-time metric.

    Args:
        on_step: optional ``on_step(env, timestep)``, called after the reset and after every
            control step of the episode (not the continuation), e.g. to grab the substep
            positions ``env.physics.substep_positions()`` for a video.
    """
    task = env.task
    if case is not None:
        task.set_next_case(case)
    timestep = env.reset()
    policy.reset(env)
    recorder = EpisodeRecorder(env, timestep.observation)
    if on_step is not None:
        on_step(env, timestep)
    while not timestep.last():
        action = task.robot_action(policy.act(timestep.observation, env))
        timestep = env.step(action)
        recorder.add(action, timestep, task.last_step)
        if on_step is not None:
            on_step(env, timestep)
    event = task.last_step.event
    outcome = event if event in ("success", "collision") else "timeout"
    continued = human_time and outcome == "success"
    if continued:
        arrivals = task.run_humans_to_goals(env.physics, human_time_cap)
    else:
        arrivals = task.human_arrival_times.copy()
    return recorder.finish(outcome, arrivals[task.human_mask], continued)


# Worker-process state: one environment and one policy per worker, built once.
_WORKER: dict = {}


def _init_worker(task_name, task_kwargs, policy, human_time, human_time_cap, slots, claim):
    torch.set_num_threads(1)  # learned policies: the processes are the parallelism
    # A slot of the shared table (pid, case being played) that this worker fills in, so that
    # the parent can name the case a dead worker was playing. The table has no lock of its
    # own: each slot has one writer, and a worker killed while holding a lock would leave
    # the parent waiting on it for ever when it reads the table; `claim` guards only the
    # choice of a slot, which the parent never takes.
    with claim:
        slot = next(i for i in range(0, len(slots), 2) if slots[i] == 0)
        slots[slot], slots[slot + 1] = os.getpid(), -1
    _WORKER.update(env=load(task_name, task_kwargs=task_kwargs), policy=policy,
                   human_time=human_time, cap=human_time_cap, slots=slots, slot=slot)


def _run_case(case):
    w = _WORKER
    w["slots"][w["slot"] + 1] = case
    record = run_episode(w["env"], w["policy"], case, w["human_time"], w["cap"])
    w["slots"][w["slot"] + 1] = -1
    return record


def _how(exitcode: int | None) -> str:
    if exitcode is None:
        return "ended"
    if exitcode < 0:
        try:
            return f"was killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"was killed by signal {-exitcode}"
    return f"exited with code {exitcode}"


def _worker_died(processes: dict, slots, in_flight: list[int]) -> WorkerDied:
    """The error naming the dead worker(s) and the case each was playing.

    The pool terminates (SIGTERM) the other workers once one has died, so the dead one is
    the one that ended otherwise; without the processes' exit codes, the cases in flight are
    named."""
    playing = {slots[i]: slots[i + 1] for i in range(0, len(slots), 2) if slots[i]}
    dead = [(pid, process.exitcode) for pid, process in processes.items()
            if process.exitcode is not None and process.exitcode != -signal.SIGTERM]
    parts = [f"worker process {pid} {_how(code)} while playing case {playing[pid]}"
             if playing.get(pid, -1) >= 0 else f"worker process {pid} {_how(code)}"
             for pid, code in dead]
    if not parts:
        shown = ", ".join(map(str, sorted(in_flight)))
        parts = [f"a worker process died while playing one of the cases {shown}"]
    return WorkerDied("evaluation stopped: " + "; ".join(parts) + " (no records are returned)")


def _run_pool(task_name, task_kwargs, policy, cases, workers, human_time, human_time_cap,
              bar) -> list[EpisodeRecord]:
    """`run_episodes` over `workers` processes: each case is one task, at most two per
    worker are queued, and the records come back in case order."""
    context = multiprocessing.get_context("fork")
    # Per worker: pid, case being played (-1: none).
    slots = context.RawArray("q", 2 * workers)
    claim = context.Lock()
    results: dict[int, EpisodeRecord] = {}
    pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                               initargs=(task_name, task_kwargs, policy, human_time,
                                         human_time_cap, slots, claim))
    try:
        queue = iter(enumerate(cases))
        running = {}
        for index, case in itertools.islice(queue, 2 * workers):
            running[pool.submit(_run_case, case)] = index, case
        # The pool's processes (private: their exit codes tell which worker died).
        processes = dict(getattr(pool, "_processes", None) or {})
        while running:
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                index, case = running.pop(future)
                try:
                    results[index] = future.result()
                except BrokenProcessPool:
                    # Once the pool has stopped, every worker has been joined, so the exit
                    # codes are known.
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise _worker_died(processes, slots,
                                       [case, *(c for _, c in running.values())]) from None
                bar.update()
                for index, case in itertools.islice(queue, 1):
                    running[pool.submit(_run_case, case)] = index, case
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return [results[i] for i in range(len(cases))]


def run_episodes(task_name: str, policy: Policy, cases: Sequence[int], *,
                 task_kwargs: dict | None = None, workers: int = 1, human_time: bool = True,
                 human_time_cap: float = HUMAN_TIME_CAP, progress: bool = False,
                 batch: int | None = None) -> list[EpisodeRecord]:
    """Plays `policy` on `cases` of a task and returns their records in case order.

    Args:
        task_name: a registered task (`scr_mj.tasks.ALL_TASKS`).
        policy: the robot policy (copied into each worker process).
        cases: case indices of the task's phase (``task_kwargs["phase"]``, default train).
        task_kwargs: keyword arguments of the task.
        workers: worker processes; 1 runs in this process. Results do not depend on it.
        human_time: run the humans on after successes (for the human-time metric).
        human_time_cap: the continuation's cap (s from the episode start).
        progress: show a progress bar (on stderr).
        batch: play `batch` scenes at once on the batched simulator (`scr_mj.batch`), in
            each of the `workers` processes, with the same records
            (`scr_mj.evaluation.batched`); a policy that keeps episode state is played one
            env at a time. None: one env per process.

    Raises:
        ValueError: on an unknown task, bad task arguments, a case out of range,
            `workers` < 1 or `batch` < 1.
        WorkerDied: a worker process died; no records are returned. An exception raised
            in a worker is raised here as it is.
    """
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    if batch is not None:
        batched.check_batch(batch)
    cases = [int(c) for c in cases]
    task_kwargs = dict(task_kwargs or {})
    phase = task_kwargs.get("phase", "train")
    for case in cases:
        scenes.case_rng(phase, case)  # validates before any work starts
    env = load(task_name, task_kwargs=task_kwargs)  # validates the task and its arguments
    if batch is not None and batched.batchable(policy):
        return batched.run_batched(task_name, policy, cases, batch=batch, workers=workers,
                                   task_kwargs=task_kwargs, human_time=human_time,
                                   human_time_cap=human_time_cap, progress=progress)
    bar = tqdm(total=len(cases), disable=not progress, unit="episode", desc=policy.name)
    try:
        if workers == 1 or len(cases) <= 1:
            records = []
            for case in cases:
                records.append(run_episode(env, policy, case, human_time, human_time_cap))
                bar.update()
        else:
            workers = min(workers, len(cases), os.cpu_count() or 1)
            records = _run_pool(task_name, task_kwargs, policy, cases, workers, human_time,
                                human_time_cap, bar)
    finally:
        bar.close()
    return records
