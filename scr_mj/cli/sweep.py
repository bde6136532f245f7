"""``scr-mj sweep``: the trainings and evaluations of a sweep file, then their tables over
seeds."""

from __future__ import annotations

from scr_mj.cli import args as cli_args

BACKENDS = ("local", "ray")


def add_parser(subparsers) -> None:
    p = cli_args.add_parser(subparsers, "sweep", run)
    p.add_argument("sweep_file", metavar="SWEEP.toml",
                   help="the sweep: policies x seeds x settings (docs/seeds.md)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="the sweep's folder: runs/VARIANT/seedN for each run, the tables")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local: job processes on this machine; ray: Ray tasks on a cluster "
                        '(pip install "scr-mj[ray]")')
    p.add_argument("--address", metavar="ADDR",
                   help="ray: the cluster, as ray.init takes it (auto, ray://HOST:10001, "
                        "local); default: RAY_ADDRESS or a new local instance")
    p.add_argument("--cpus-per-run", type=cli_args.positive_int, default=2, metavar="N",
                   help="CPUs of each run: its worker processes and torch threads, and the "
                        "CPU request of its Ray task")
    p.add_argument("--parallel", type=cli_args.positive_int, metavar="N",
                   help="local: runs at a time (default: the cores over --cpus-per-run)")
    p.add_argument("--dry-run", action="store_true",
                   help="check the file and the folders, print each run's state, run nothing")
    p.add_argument("--quiet", action="store_true", help="report only failures and the end")
    p.add_argument("--export-checkpoints", metavar="DEST",
                   help="write what each started run needs to go on elsewhere (checkpoint, "
                        "logs, status; no replay memory; files <= 2 MB) into DEST, run "
                        "nothing (docs/seeds.md)")
    p.add_argument("--restore-checkpoints", metavar="SRC",
                   help="first put the runs --export-checkpoints wrote into SRC back into "
                        "--out (runs already there are kept), then run the sweep")


def run(args) -> int:
    """Trains and evaluates every run of a sweep file that is not finished, then writes the
    tables over seeds.

    A finished run is never redone and a killed sweep continues where it stopped. Each run
    is evaluated on the test scenes (robot visible and invisible, as paper-tables does). A
    run that fails is reported with the end of its log, the others go on, and the exit
    status is then 1. ``--export-checkpoints`` writes what the started runs need to go on
    on another machine and runs nothing; ``--restore-checkpoints`` puts such runs back first.
    """
    from scr_mj.sweep import load_sweep, run_sweep  # torch and the simulator: only now

    if args.address and args.backend != "ray":
        raise ValueError("--address is for --backend ray")
    if args.parallel and args.backend != "local":
        raise ValueError("--parallel is for --backend local (Ray places the runs itself)")
    sweep = load_sweep(args.sweep_file)
    if args.export_checkpoints:
        if args.restore_checkpoints:
            raise ValueError("--export-checkpoints and --restore-checkpoints: one at a time")
        from scr_mj.sweep.carry import export_runs

        manifest = export_runs(sweep, args.out, args.export_checkpoints)
        for run_id, run in manifest["runs"].items():
            size = sum(f["bytes"] for f in run["files"].values())
            pieces = sum(len(f["pieces"]) for f in run["files"].values())
            print(f"  {run_id}: {run['state']}, {pieces} files, {size / 1e6:.2f} MB")
        print(f"{len(manifest['runs'])} runs carried into {args.export_checkpoints}")
        return 0
    if args.restore_checkpoints:
        from scr_mj.sweep.carry import restore_runs

        for run_id, what in restore_runs(args.restore_checkpoints, args.out).items():
            print(f"  {run_id}: {what}")
    return run_sweep(sweep, args.out, backend=args.backend, address=args.address,
                     cpus=args.cpus_per_run, parallel=args.parallel, quiet=args.quiet,
                     dry_run=args.dry_run)
