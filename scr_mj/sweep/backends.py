"""Where a sweep's runs execute: local worker processes, or Ray tasks on a cluster.

Both run each run as ``python -m scr_mj.sweep.job`` in a process of its own, its output in
the run's ``sweep.log``, so a crash of any kind (an exception, a killed or crashed process)
is that run's alone: it is reported with the tail of its log and the others go on.

- `run_local`: as many runs at a time as the cores hold runs of ``cpus`` each (one at a time
  on 2 cores with the default 2), in the order given.
- `run_ray`: each run a Ray task requesting ``cpus`` CPUs; Ray places them. A worker that
  sees the sweep's folder (the same machine, or a shared file system) works in it; any
  other works in a scratch folder of its own and returns the run's product (weights,
  config, logs, evaluations, status; not the checkpoint or replay memory), which the driver
  writes into the sweep's folder.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from scr_mj.sweep import folders

#: How often (s) the driver looks at the running runs.
POLL_SECONDS = 2.0


@dataclasses.dataclass
class Outcome:
    """How one run ended: ``returncode`` 0 when it finished, else the tail of its log."""

    run_id: str
    returncode: int
    seconds: float
    log_tail: str = ""


def job_command(folder, cpus: int) -> list[str]:
    return [sys.executable, "-m", "scr_mj.sweep.job", str(folder), "--cpus", str(cpus)]


def _start(folder: Path, cpus: int) -> subprocess.Popen:
    """Starts the run's job, its output appended to the run's log."""
    with open(folder / folders.LOG_FILE, "ab") as log:
        log.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {' '.join(job_command(folder, cpus))}"
                  "\n".encode())
        log.flush()
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        return subprocess.Popen(job_command(folder, cpus), stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env)


def local_slots(cpus: int) -> int:
    """Runs at a time on this machine: its cores over the CPUs of a run (at least 1)."""
    return max(1, (os.cpu_count() or 1) // cpus)


class _Children:
    """The job processes started by this driver, ended with it (SIGTERM, SIGINT)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.running: dict[str, subprocess.Popen] = {}

    def add(self, run_id, process):
        with self.lock:
            self.running[run_id] = process

    def remove(self, run_id):
        with self.lock:
            self.running.pop(run_id, None)

    def terminate(self):
        with self.lock:
            for process in self.running.values():
                if process.poll() is None:
                    process.terminate()
            for process in self.running.values():
                try:
                    process.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    process.kill()


def run_local(runs: Sequence[tuple[str, Path]], cpus: int = 2,
              on_poll: Callable[[dict[str, str]], None] | None = None,
              on_end: Callable[[Outcome], None] | None = None,
              slots: int | None = None) -> list[Outcome]:
    """Runs `runs` ((run id, folder) pairs whose ``run.json`` is written) in a pool of
    `slots` job processes (default `local_slots`); returns their outcomes in the same order.

    Args:
        on_poll: called every `POLL_SECONDS` with {run id: progress} of the running runs
            (`folders.progress`).
        on_end: called as each run ends.
    """
    slots = slots or local_slots(cpus)
    children = _Children()
    running: dict[str, Path] = {}
    outcomes: dict[str, Outcome] = {}

    def one(run_id: str, folder: Path) -> Outcome:
        start = time.time()
        process = _start(folder, cpus)
        children.add(run_id, process)
        running[run_id] = folder
        try:
            code = process.wait()
        finally:
            children.remove(run_id)
            running.pop(run_id, None)
        outcome = Outcome(run_id, code, time.time() - start,
                          "" if code == 0 else folders.log_tail(folder))
        outcomes[run_id] = outcome
        if on_end is not None:
            on_end(outcome)
        return outcome

    previous = signal.getsignal(signal.SIGTERM)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: (children.terminate(), sys.exit(143)))
    try:
        with ThreadPoolExecutor(max_workers=slots) as pool:
            futures = [pool.submit(one, run_id, folder) for run_id, folder in runs]
            while not all(f.done() for f in futures):
                time.sleep(POLL_SECONDS)
                if on_poll is not None and running:
                    on_poll({run_id: folders.progress(folder)
                             for run_id, folder in dict(running).items()})
            for future in futures:
                future.result()  # re-raises a failure of the driver's own code
    except BaseException:
        children.terminate()
        raise
    finally:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, previous)
    return [outcomes[run_id] for run_id, _ in runs]


# -- Ray ----------------------------------------------------------------------------------------
def _ray_job(run_id: str, given: dict[str, bytes], root: str, token: str, cpus: int,
             board) -> dict:
    """The body of a run's Ray task: the job in the sweep's folder if this worker sees it,
    else in a scratch folder holding the files `given` (`_given`), whose product it
    returns."""
    shared_folder = Path(root) / folders.RUNS_DIR / run_id
    marker = Path(root) / folders.MARKER
    shared = marker.is_file() and marker.read_text().strip() == token
    folder = shared_folder if shared else (Path(tempfile.gettempdir()) / "scr_mj_sweep" / token
                                           / run_id)
    folder.mkdir(parents=True, exist_ok=True)
    if not shared:
        folders.write_product(folder, given)
    start = time.time()
    process = _start(folder, cpus)
    while process.poll() is None:
        board.update.remote(run_id, folders.progress(folder))
        time.sleep(POLL_SECONDS)
    code = process.returncode
    return {"returncode": code, "seconds": time.time() - start, "shared": shared,
            "host": os.uname().nodename,
            "log_tail": "" if code == 0 else folders.log_tail(folder),
            "files": {} if shared else folders.product_files(folder)}


def _given(folder) -> dict[str, bytes]:
    """What a worker that does not see the sweep's folder needs of a run: its ``run.json``,
    and the product of a run trained already (an adopted run, or one whose evaluation is
    missing), which it then only evaluates."""
    folder = Path(folder)
    if folders.is_trained(folder):
        return folders.product_files(folder)
    return {folders.RUN_FILE: (folder / folders.RUN_FILE).read_bytes()}


def run_ray(runs: Sequence[tuple[str, Path]], root, cpus: int = 2, address: str | None = None,
            on_poll: Callable[[dict[str, str]], None] | None = None,
            on_end: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """Runs `runs` as Ray tasks of `cpus` CPUs each and gathers them on this driver.

    Args:
        root: the sweep's folder.
        address: the cluster (``ray.init(address=...)``: ``auto``, ``ray://HOST:10001``,
            ``local`` for a new local instance); None: Ray's default (``RAY_ADDRESS``, or a
            new local instance).
        on_poll: called every `POLL_SECONDS` with {run id: progress} of the running runs.

    Raises:
        ValueError: Ray is not installed (``pip install "scr-mj[ray]"``) or the cluster
            cannot be reached.
    """
    try:  # an optional extra, imported only by this backend
        import ray
    except ImportError:
        raise ValueError('the Ray backend needs Ray: pip install "scr-mj[ray]"') from None

    root = Path(root)
    token = folders.sweep_id(root)
    started_here = not ray.is_initialized()
    if started_here:
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as error:
            raise ValueError(f"cannot reach the Ray cluster at {address!r}: {error}") from None

    @ray.remote(num_cpus=0)
    class Board:
        """Where the tasks post their progress for the driver."""

        def __init__(self):
            self.progress = {}

        def update(self, run_id, text):
            self.progress[run_id] = text

        def done(self, run_id):
            self.progress.pop(run_id, None)

        def snapshot(self):
            return dict(self.progress)

    task = ray.remote(num_cpus=cpus, max_retries=0)(_ray_job)
    board = Board.remote()
    pending = {}
    for run_id, folder in runs:
        pending[task.remote(run_id, _given(folder), str(root.resolve()), token, cpus,
                            board)] = (run_id, Path(folder))
    outcomes: dict[str, Outcome] = {}
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_SECONDS)
            for ref in done:
                run_id, folder = pending.pop(ref)
                try:
                    answer = ray.get(ref)
                except Exception as error:  # the task itself died (node lost, ...)
                    answer = {"returncode": -1, "seconds": 0.0, "files": {},
                              "log_tail": f"Ray task failed: {type(error).__name__}: {error}"}
                if answer["files"]:
                    folders.write_product(folder, answer["files"])
                board.done.remote(run_id)
                outcome = Outcome(run_id, answer["returncode"], answer["seconds"],
                                  answer["log_tail"])
                outcomes[run_id] = outcome
                if on_end is not None:
                    on_end(outcome)
            if on_poll is not None and pending:
                progress = ray.get(board.snapshot.remote())
                if progress:
                    on_poll(progress)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started_here:
            ray.shutdown()
    return [outcomes[run_id] for run_id, _ in runs]
