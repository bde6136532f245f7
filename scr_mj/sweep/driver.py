"""`scr-mj sweep`: plan a sweep's runs, run those not finished, and aggregate them.

The plan checks every run folder against the sweep file before anything runs (a folder made
for another training is refused, as is a run trained before that a run would adopt but that
was trained otherwise), so that a sweep is idempotent: a finished run is never redone, a run
killed half-way resumes from its checkpoint, and a run whose evaluation is missing is only
evaluated. Adopted runs (`scr_mj.sweep.adopt`) are copied in first; runs that need only
their evaluations go before those that need training. Progress is printed per run and
overall; a run that fails is reported with the tail of its log, the others go on, and the
sweep's exit code says so.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

from scr_mj import atomic
from scr_mj.sweep import adopt, backends, folders
from scr_mj.sweep.aggregate import aggregate
from scr_mj.sweep.spec import Sweep

BACKENDS = ("local", "ray")
PLAN_FILE = "sweep.json"


@dataclasses.dataclass
class Planned:
    """A run of the sweep with its folder and its state before the sweep starts."""

    entry: object
    folder: Path
    state: str


def plan(sweep: Sweep, out) -> list[Planned]:
    """Each run's folder and state (`folders.state`).

    Raises:
        folders.RunFolderError: naming every folder that disagrees with its sweep entry.
    """
    out = Path(out)
    planned, problems = [], []
    for entry in sweep.runs:
        folder = folders.run_folder(out, entry)
        try:
            folders.check_folder(folder, entry)
            if _to_adopt(entry, folder):
                adopt.check_source(entry, sweep.evaluation)
        except folders.RunFolderError as error:
            problems.append(str(error))
            continue
        planned.append(Planned(entry, folder, folders.state(folder, sweep.evaluation)))
    if problems:
        raise folders.RunFolderError("\n".join(problems))
    return planned


def _to_adopt(entry, folder: Path) -> bool:
    """Whether `entry` adopts an earlier training not yet (or not wholly) copied into its
    `folder`: an adopted run is never trained."""
    return entry.adopt is not None and not folders.is_trained(folder)


class Progress:
    """Prints each run's progress (at most every `every` seconds a run) and the sweep's."""

    def __init__(self, total: int, done: int, quiet: bool = False, every: float = 30.0,
                 stream=None):
        self.total, self.done, self.failed = total, done, 0
        self.quiet, self.every = quiet, every
        self.stream = stream or sys.stdout
        self.shown: dict[str, tuple[str, float]] = {}
        self.start = time.time()

    def _print(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def overall(self) -> str:
        return (f"[{self.done + self.failed}/{self.total}] {self.done} done, {self.failed} "
                f"failed, {time.time() - self.start:.0f} s")

    def poll(self, progress: dict[str, str]) -> None:
        if self.quiet:
            return
        now = time.time()
        for run_id, text in sorted(progress.items()):
            if text == "done":  # said by `end`
                continue
            last = self.shown.get(run_id)
            if last is None or (last[0] != text and now - last[1] >= self.every):
                self.shown[run_id] = (text, now)
                self._print(f"{self.overall()} | {run_id}: {text}")

    def end(self, outcome: backends.Outcome) -> None:
        self.shown.pop(outcome.run_id, None)
        if outcome.returncode == 0:
            self.done += 1
            if not self.quiet:
                self._print(f"{self.overall()} | {outcome.run_id}: done in "
                            f"{outcome.seconds:.0f} s")
        else:
            self.failed += 1
            self._print(f"{self.overall()} | {outcome.run_id}: FAILED (exit "
                        f"{outcome.returncode}); the end of its log:\n{outcome.log_tail}")


def write_plan(sweep: Sweep, out) -> None:
    """``OUT/sweep.json``: the sweep's runs and evaluation, for the record."""
    data = {"sweep_file": sweep.path, "evaluation": sweep.evaluation.to_dict(),
            "runs": [{"run": e.run_id, **e.to_dict()} for e in sweep.runs]}
    atomic.write_text(Path(out) / PLAN_FILE, json.dumps(data, indent=1) + "\n")


def run_sweep(sweep: Sweep, out, backend: str = "local", address: str | None = None,
              cpus: int = 2, parallel: int | None = None, quiet: bool = False,
              dry_run: bool = False, stream=None) -> int:
    """Runs the sweep into folder `out` and aggregates it; returns the exit code (0: every
    run finished, 1: some failed).

    Args:
        backend: ``local`` (a pool of job processes on this machine) or ``ray``.
        address: the Ray cluster (`backends.run_ray`).
        cpus: CPUs of each run (its processes for demonstrations, validation and
            evaluation, and its torch threads; the CPU request of its Ray task).
        parallel: local backend: runs at a time (default: the cores over `cpus`).
        dry_run: only print the plan.

    Raises:
        ValueError: a bad backend or CPU count, or run folders that disagree with the sweep,
            before anything runs.
    """
    stream = stream or sys.stdout
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if isinstance(cpus, bool) or not isinstance(cpus, int) or cpus < 1:
        raise ValueError(f"cpus per run must be an int >= 1, got {cpus!r}")
    if parallel is not None and (isinstance(parallel, bool) or not isinstance(parallel, int)
                                 or parallel < 1):
        raise ValueError(f"runs at a time must be an int >= 1, got {parallel!r}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r} exists and is not a folder")
    planned = plan(sweep, out)
    todo = [p for p in planned if p.state != "done"]
    counts = {s: sum(p.state == s for p in planned) for s in
              ("done", "new", "started", "trained", "failed")}
    print(f"sweep {sweep.path}: {len(planned)} runs ("
          + ", ".join(f"{n} {s}" for s, n in counts.items() if n) + f"), into {out}",
          file=stream, flush=True)
    if dry_run:
        for p in planned:
            adopts = f" (adopts {adopt.source_folder(p.entry)})" if _to_adopt(
                p.entry, p.folder) else ""
            print(f"  {p.entry.run_id}: {p.state}{adopts}, in {p.folder}", file=stream)
        return 0
    out.mkdir(parents=True, exist_ok=True)
    folders.sweep_id(out)
    write_plan(sweep, out)
    for p in todo:
        if _to_adopt(p.entry, p.folder):
            p.state = adopt.adopt(p.folder, p.entry, sweep.evaluation)["state"]
            print(f"  {p.entry.run_id}: adopted from {adopt.source_folder(p.entry)} "
                  f"({'evaluated' if p.state == 'done' else 'to be evaluated'})", file=stream)
        else:
            folders.write_run(p.folder, p.entry, sweep.evaluation)
    # Evaluations only (adopted or trained runs) before trainings; else the file's order.
    todo = sorted((p for p in todo if p.state != "done"), key=lambda p: p.state != "trained")
    progress = Progress(len(planned), len(planned) - len(todo), quiet=quiet, stream=stream)
    runs = [(p.entry.run_id, p.folder) for p in todo]
    if backend == "local":
        outcomes = backends.run_local(runs, cpus=cpus, on_poll=progress.poll,
                                      on_end=progress.end, slots=parallel)
    else:
        outcomes = backends.run_ray(runs, out, cpus=cpus, address=address,
                                    on_poll=progress.poll, on_end=progress.end)
    failed = [o for o in outcomes if o.returncode != 0]
    try:
        slots = parallel or backends.local_slots(cpus)  # machines like this one
        written = aggregate([out], out, slots_per_machine=slots)
        print(f"tables over seeds of {written['results']} evaluations: "
              f"{', '.join(str(f) for f in written['files'])}", file=stream)
    except ValueError as error:  # nothing finished yet
        print(f"no tables: {error}", file=stream)
    if failed:
        print(f"{len(failed)} of {len(planned)} runs failed: "
              f"{', '.join(o.run_id for o in failed)} (their logs: RUN/{folders.LOG_FILE})",
              file=stream)
        return 1
    print(f"all {len(planned)} runs finished", file=stream)
    return 0
