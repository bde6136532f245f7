"""What `scr-mj sweep` adds to a run's own cost, measured on a tiny run.

A run's own cost is that of training it and evaluating it (robot visible, invisible) by
hand, in one process: `train`, then `paper_tables.evaluate_test` twice (cheaper than the
three commands `scr-mj train` and `scr-mj evaluate` x 2, which import everything three
times). The sweep's cost for the same run is that of `run_sweep` on a one-run sweep in a fresh
folder: planning, the run's job process (an interpreter and imports of its own), its status
writes, the driver's polling and the aggregation into tables and figures. Both are measured
in CPU seconds (the processes and every process they waited for), which stay meaningful on a
machine shared with other work, where wall clocks do not; the wall clocks are printed too.
On a busy machine the two end-to-end CPU totals vary from run to run by more than the
sweep's cost, so the sweep's own work is also measured piece by piece: the driver's imports
(the job process's imports replace those of the by-hand process), the plan of a finished
sweep, the aggregation, and the polling, the one cost that grows with a run's length (one
look at a run folder, `folders.progress`, every `backends.POLL_SECONDS`, counted per hour).
Their sum is the sweep's cost; it is also given as a share of a one-hour run.

    python benchmarks/sweep_overhead.py [--repeats 3] [--cpus 2]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

TINY = """
seeds = [0]

[settings]
il_episodes = 4
il_epochs = 2
episodes = 20
batches_per_episode = 10
batch_size = 32
val_every = 10
val_episodes = 4
checkpoint_every = 5

[evaluate]
episodes = 20

[[runs]]
policy = "sarl"
"""

_DIRECT = textwrap.dedent("""
    import sys
    from scr_mj.evaluation.paper_tables import evaluate_test
    from scr_mj.sweep import load_sweep
    from scr_mj.training.run import train
    sweep = load_sweep(sys.argv[1])
    entry, cpus = sweep.runs[0], int(sys.argv[3])
    config = entry.train_config(cpus)
    train(config, sys.argv[2], progress=False)
    for setting in sweep.evaluation.settings:
        evaluate_test(entry.policy, sys.argv[2] + "/policy.pt", setting,
                      sweep.evaluation.episodes, workers=cpus, dynamics=config.dynamics)
""")

_SWEEP = textwrap.dedent("""
    import io, sys
    from scr_mj.sweep import load_sweep, run_sweep
    sys.exit(run_sweep(load_sweep(sys.argv[1]), sys.argv[2], cpus=int(sys.argv[3]),
                       quiet=True, stream=io.StringIO()))
""")


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def measure(script: str, *argv) -> tuple[float, float]:
    """CPU seconds (the process and all it waited for) and wall seconds of a script."""
    cpu, start = _cpu(), time.time()
    subprocess.run([sys.executable, "-c", script, *map(str, argv)], check=True,
                   capture_output=True)
    return _cpu() - cpu, time.time() - start


_IMPORTS = "import scr_mj.sweep, scr_mj.sweep.job, scr_mj.training.run"


def aggregate_seconds(folder: Path) -> float:
    """CPU seconds of the aggregation of a finished sweep folder (tables and figures)."""
    from scr_mj.sweep import aggregate

    start = time.process_time()
    aggregate([folder], folder)
    return time.process_time() - start


def plan_seconds(sweep_file: Path, folder: Path) -> float:
    """CPU seconds of planning a finished sweep (checking every run folder)."""
    from scr_mj.sweep import load_sweep, plan

    start = time.process_time()
    plan(load_sweep(sweep_file), folder)
    return time.process_time() - start


def poll_seconds(folder: Path, reps: int = 500) -> float:
    """CPU seconds of one look at a run folder (its status, run entry and log tail)."""
    from scr_mj.sweep import folders

    start = time.process_time()
    for _ in range(reps):
        folders.progress(folder)
    return (time.process_time() - start) / reps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cpus", type=int, default=2)
    args = parser.parse_args()
    from scr_mj.sweep.backends import POLL_SECONDS

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sweep_file = tmp / "tiny.toml"
        sweep_file.write_text(TINY)
        for repeat in range(args.repeats):
            own = measure(_DIRECT, sweep_file, tmp / f"direct{repeat}", args.cpus)
            swept = measure(_SWEEP, sweep_file, tmp / f"sweep{repeat}", args.cpus)
            look = poll_seconds(tmp / f"sweep{repeat}" / "runs" / "sarl" / "seed0")
            tables = aggregate_seconds(tmp / f"sweep{repeat}")
            imports = measure(_IMPORTS)[0]
            planning = plan_seconds(sweep_file, tmp / f"sweep{repeat}")
            rows.append((own, swept, look, tables, imports, planning))
            print(f"repeat {repeat}: by hand {own[0]:.1f} s CPU ({own[1]:.0f} s wall), "
                  f"by the sweep {swept[0]:.1f} s CPU ({swept[1]:.0f} s wall)", flush=True)
    own = [r[0][0] for r in rows]
    extra = [r[1][0] - r[0][0] for r in rows]
    look, tables, imports, planning = (statistics.median(r[i] for r in rows) for i in (2, 3, 4, 5))
    per_hour = look * 3600 / POLL_SECONDS
    fixed = imports + planning + tables
    print(f"\nmachine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    print(f"end to end over {args.repeats}: by hand {min(own):.1f}-{max(own):.1f} s CPU; "
          f"the sweep minus by hand {min(extra):+.1f} to {max(extra):+.1f} s CPU")
    print(f"the sweep's own work (medians): driver imports {imports:.1f} s, plan {planning:.2f} s,"
          f" aggregation {tables:.1f} s: {fixed:.1f} s CPU once a sweep; polling "
          f"{look * 1e3:.2f} ms a look, {per_hour:.1f} s CPU per hour of a run")
    print(f"on one run of an hour: {(fixed + per_hour) / 3600:.2%}; per run of an hour in a "
          f"sweep of 9 such runs: {(fixed / 9 + per_hour) / 3600:.2%}")


if __name__ == "__main__":
    main()
