"""The fault suite: corrupt, truncated or hostile files, dead workers and killed trainings.

Every file a run reads back, truncated, emptied or randomised, gives an error naming it;
weights with NaN or a flipped byte are refused; an output path must be a regular file or
absent; a dead evaluation worker stops the run in one line, with no result file; a training
killed at any moment (seeded) resumes to the bit-identical result of an uninterrupted one,
and a training that meets a non-finite loss stops, keeping its last good checkpoint. The
long cases are marked slow (docs/reliability.md lists them with their last results).
"""

import json
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from scr_mj import atomic, checkpoints, files, run_folder
from scr_mj.checkpoints import content_digest, file_digest, load_torch, save_torch
from scr_mj.cli import main
from scr_mj.evaluation import report, run_episodes
from scr_mj.evaluation.runner import WorkerDied
from scr_mj.policies import ValueConfig, ValuePolicy, make_policy
from scr_mj.training.config import TrainConfig
from scr_mj.training.curves import read_curves
from scr_mj.training.run import TrainingStopped, train

TINY = dict(il_episodes=6, il_epochs=2, episodes=4, batches_per_episode=3, batch_size=16,
            val_every=2, val_episodes=1, checkpoint_every=2, target_update=2, workers=1,
            capacity=2000, torch_threads=1)
CORRUPTIONS = ("truncated", "emptied", "randomised")
#: A Python that runs the command line, whatever module layout the CLI has.
CLI = [sys.executable, "-c", "import sys; from scr_mj.cli import main; sys.exit(main())"]


def corrupt(path: Path, how: str, seed: int = 0) -> None:
    data = path.read_bytes()
    if how == "truncated":
        path.write_bytes(data[:len(data) // 2])
    elif how == "emptied":
        path.write_bytes(b"")
    else:
        path.write_bytes(np.random.default_rng(seed).bytes(max(len(data), 64)))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A finished tiny run (cadrl; validations at RL episodes 2 and 4), its result files and
    a status.json, to copy and damage."""
    out = tmp_path_factory.mktemp("faults") / "run"
    config = TrainConfig(policy="cadrl", seed=3, **dict(TINY, episodes=2))
    train(config, out, progress=False)
    (out / run_folder.STATUS_NAME).write_text(json.dumps({"final": True}))
    records = run_episodes("circle_crossing", make_policy("orca"), [0], human_time=False)
    result = report.build_result(records, {"policy": {"name": "orca"}})
    report.write_result(out / "r.json", result)
    report.write_result(out / "r.json.gz", result)
    return out


@pytest.fixture
def run_copy(run_dir, tmp_path):
    shutil.copytree(run_dir, tmp_path / "run")
    return tmp_path / "run"


def _resume(run, episodes=4):
    config = TrainConfig(policy="cadrl", seed=3, **dict(TINY, episodes=episodes))
    return train(config, run, resume=True, progress=False)


def _memory_file(run):
    (path,) = run.glob("memory_*.npz")
    return path


# Each file a run reads back, and the reader that must name it when it is damaged.
READERS = {
    "policy.pt": lambda run: ValuePolicy.load(run / "policy.pt"),
    "validated weights": lambda run: make_policy(
        "cadrl", weights=str(run_folder.validated_weights(run, 2))),
    "checkpoint.pt": _resume,
    "replay memory": _resume,
    "log.csv": _resume,
    "val.csv": _resume,
    "config.json": lambda run: _train_cli(run),
    "config.json (provenance)": lambda run: report.weights_provenance(run / "policy.pt"),
    "status.json": lambda run: report.weights_provenance(run / "policy.pt"),
    "curves.csv": lambda run: read_curves(run / run_folder.CURVES_NAME),
    "result .json": lambda run: report.load_result(run / "r.json"),
    "result .json.gz": lambda run: report.load_result(run / "r.json.gz"),
}
PATHS = {
    "policy.pt": lambda run: run / "policy.pt",
    "validated weights": lambda run: run_folder.validated_weights(run, 2),
    "checkpoint.pt": lambda run: run / run_folder.CHECKPOINT_NAME,
    "replay memory": _memory_file,
    "log.csv": lambda run: run / run_folder.LOG_NAME,
    "val.csv": lambda run: run / run_folder.VAL_NAME,
    "config.json": lambda run: run / run_folder.CONFIG_NAME,
    "config.json (provenance)": lambda run: run / run_folder.CONFIG_NAME,
    "status.json": lambda run: run / run_folder.STATUS_NAME,
    "curves.csv": lambda run: run / run_folder.CURVES_NAME,
    "result .json": lambda run: run / "r.json",
    "result .json.gz": lambda run: run / "r.json.gz",
}


def _train_cli(run):
    """`scr-mj train --resume`, which reads the run's config.json; its error raised."""
    raise ValueError(_cli_error(["train", "--policy", "cadrl", "--out", str(run), "--resume",
                                 "--quiet"]))


def _cli_error(argv) -> str:
    """The command's error output (it must fail with exit code 2)."""
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    assert code == 2, err.getvalue()
    return err.getvalue()


@pytest.mark.parametrize("how", CORRUPTIONS)
@pytest.mark.parametrize("kind", list(READERS))
def test_every_file_a_run_reads_when_damaged_gives_an_error_naming_it(kind, how, run_copy):
    path = PATHS[kind](run_copy)
    corrupt(path, how)
    with pytest.raises(ValueError) as error:
        READERS[kind](run_copy)
    assert path.name in str(error.value), str(error.value)
    assert "\n" not in str(error.value).strip()


@pytest.mark.parametrize("compress", [False, True])
def test_a_flipped_byte_in_weights_is_refused(compress, tmp_path):
    torch.manual_seed(0)
    path = tmp_path / "policy.pt"
    ValuePolicy("sarl", ValueConfig("sarl")).save(path, compress=compress)
    ValuePolicy.load(path)
    data = bytearray(path.read_bytes())
    for offset in (len(data) // 3, len(data) // 2, 2 * len(data) // 3):
        flipped = bytearray(data)
        flipped[offset] ^= 0x04
        path.write_bytes(bytes(flipped))
        with pytest.raises(ValueError, match="policy.pt.*(corrupt|integrity|CRC)"):
            ValuePolicy.load(path)


def test_weights_without_a_hash_still_load_and_are_crc_checked(tmp_path):
    """Files from before the integrity hash load; a flipped byte in their tensors is caught
    by the zip archive's CRC-32."""
    torch.manual_seed(0)
    data = ValuePolicy("sarl", ValueConfig("sarl")).checkpoint()
    path = tmp_path / "old.pt"
    torch.save(data, path)
    assert torch.equal(ValuePolicy.load(path).net.mlp1[0].weight, data["state_dict"][
        "mlp1.0.weight"])
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0x10
    path.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="old.pt.*CRC-32"):
        ValuePolicy.load(path)


def test_an_edited_file_fails_its_integrity_check(tmp_path):
    path = tmp_path / "p.pt"
    ValuePolicy("cadrl", ValueConfig("cadrl")).save(path)
    data = torch.load(path, weights_only=True)
    data["state_dict"]["value.0.bias"] += 1.0  # the hash is that of the old numbers
    torch.save(data, path)
    with pytest.raises(ValueError, match="p.pt.*fails its integrity check"):
        ValuePolicy.load(path)


@pytest.mark.parametrize("with_hash", [False, True])
def test_weights_with_nan_are_refused_and_evaluate_fails(with_hash, tmp_path, capsys):
    torch.manual_seed(0)
    data = ValuePolicy("sarl", ValueConfig("sarl")).checkpoint()
    data["state_dict"]["mlp3.0.weight"][3, :5] = float("nan")
    if with_hash:  # as a writer without the finiteness check would have written it
        data[checkpoints.HASH_KEY] = content_digest(data)
    path = tmp_path / "nan.pt"
    torch.save(data, path)
    with pytest.raises(ValueError, match=r"nan.pt.*NaN or infinite.*mlp3.0.weight: 5 of"):
        ValuePolicy.load(path)
    out = tmp_path / "r.json"
    assert main(["evaluate", "--policy", "sarl", "--weights", str(path), "--episodes", "2",
                 "--workers", "1", "--out", str(out), "--quiet"]) == 2
    assert "nan.pt" in capsys.readouterr().err and not out.exists()
    with pytest.raises(ValueError, match="refusing to write.*NaN"):
        save_torch(tmp_path / "again.pt", data)
    assert not (tmp_path / "again.pt").exists()


def test_a_checkpoint_with_nan_does_not_resume(run_copy):
    path = run_copy / run_folder.CHECKPOINT_NAME
    data = load_torch(path)
    data["policy"]["state_dict"]["value.0.weight"][0, 0] = float("nan")
    data[checkpoints.HASH_KEY] = content_digest(data)
    torch.save(data, path)
    with pytest.raises(ValueError, match=r"checkpoint.pt.*NaN.*policy/state_dict/value.0.weigh"):
        _resume(run_copy)


def test_compressed_weights_load_as_the_same_numbers(tmp_path):
    torch.manual_seed(1)
    policy = ValuePolicy("lstm_rl", ValueConfig("lstm_rl"))
    policy.save(tmp_path / "plain.pt")
    policy.save(tmp_path / "small.pt", compress=True)
    assert (tmp_path / "small.pt").read_bytes().startswith(checkpoints.XZ_MAGIC)
    assert file_digest(tmp_path / "plain.pt") == file_digest(tmp_path / "small.pt")
    a, b = (ValuePolicy.load(tmp_path / n).net.state_dict() for n in ("plain.pt", "small.pt"))
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_training_stops_at_a_non_finite_loss_and_keeps_its_last_good_checkpoint(tmp_path):
    settings = dict(TINY, val_every=0, rl_lr=1e6)  # diverges in the first RL updates
    out = tmp_path / "run"
    (tmp_path / "c.json").write_text(json.dumps(settings))
    error = _cli_error(["train", "--policy", "cadrl", "--out", str(out), "--config",
                        str(tmp_path / "c.json"), "--quiet"])
    assert error.count("\n") == 1, error
    assert re.search(r"training stopped at RL episode 0: the value loss is (nan|inf) at "
                     r"optimiser step \d of 3", error), error
    assert f"the last good checkpoint is {out / 'checkpoint.pt'} (RL episode 0)" in error
    data = load_torch(out / "checkpoint.pt")  # finite, it loaded
    assert (data["stage"], data["episode"]) == ("rl", 0)
    assert not (out / "policy.pt").exists()


def test_training_stops_at_non_finite_weights(tmp_path, monkeypatch):
    from scr_mj.training import learner

    original = learner.ValueLearner.epoch

    def epoch(self):  # finite losses, but the last update left an infinite weight
        loss = original(self)
        with torch.no_grad():
            self.net.value[0].bias[2] = float("inf")
        return loss

    monkeypatch.setattr(learner.ValueLearner, "epoch", epoch)
    with pytest.raises(TrainingStopped, match=r"imitation epoch 0: the value network has NaN "
                                              r"or infinite weights \(value.0.bias: 1 of"):
        train(TrainConfig(policy="cadrl", **TINY), tmp_path / "run", progress=False)


def test_a_half_written_last_log_line_is_dropped_on_resume(run_dir, tmp_path, capsys):
    """A run killed while appending a log row leaves half a line; that row came after its
    last checkpoint, so resuming drops it and writes it again: the same run as without."""
    full = tmp_path / "full"
    train(TrainConfig(policy="cadrl", seed=3, **TINY), full, progress=False)
    cut = tmp_path / "cut"
    shutil.copytree(run_dir, cut)
    for name in (run_folder.LOG_NAME, run_folder.VAL_NAME):
        with open(cut / name, "a") as f:
            f.write("rl,2,0.49" if name == run_folder.LOG_NAME else "4,0.")
    _resume(cut)
    assert "dropping its half-written last line" in capsys.readouterr().out
    assert file_digest(full / "policy.pt") == file_digest(cut / "policy.pt")
    for name in (run_folder.LOG_NAME, run_folder.VAL_NAME):
        rows = [{k: v for k, v in r.items() if k != "elapsed_s"}
                for r in files.read_csv(cut / name, run_folder.LOG_FIELDS
                                        if name == run_folder.LOG_NAME
                                        else run_folder.VAL_FIELDS)]
        assert rows == [{k: v for k, v in r.items() if k != "elapsed_s"}
                        for r in files.read_csv(full / name, run_folder.LOG_FIELDS
                                                if name == run_folder.LOG_NAME
                                                else run_folder.VAL_FIELDS)]


def test_a_malformed_log_line_and_a_non_utf8_log_are_named(run_copy):
    log = run_copy / run_folder.LOG_NAME
    lines = log.read_text().splitlines(keepends=True)
    log.write_text("".join([*lines[:2], "il,x,,,,,0.5,3,1.0\r\n", *lines[2:]]))
    with pytest.raises(ValueError, match=r"training log .*log.csv' line 3: index is 'x'"):
        _resume(run_copy)
    log.write_bytes(b"".join(line.encode() for line in lines).replace(b"rl", b"r\xe9", 1))
    with pytest.raises(ValueError, match=r"log.csv' is not UTF-8 text \(byte \d+ is 0xe9\)"):
        _resume(run_copy)
    log.write_text("".join(lines[:-1]))  # a whole row lost: the log no longer fits
    with pytest.raises(ValueError, match="log.csv' lacks rows from before the checkpoint "
                                         r"\(RL episode 2\)"):
        _resume(run_copy)


def test_replay_memory_arrays_are_checked(run_copy):
    path = _memory_file(run_copy)
    with np.load(path) as data:
        arrays = dict(data)
    arrays["reward"] = arrays["reward"][:-1]
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=r"memory_\d+.npz' is corrupt: reward has shape"):
        _resume(run_copy)
    arrays["reward"] = np.full(len(arrays["done"]), np.nan, np.float32)
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=r"memory_\d+.npz' holds NaN or infinite values in "
                                         "reward"):
        _resume(run_copy)


def test_parse_errors_of_json_files_name_them(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ValueError, match="deep.json' is nested too deeply"):
        files.read_json(path)
    path.write_text('{"a": 1,')
    with pytest.raises(ValueError, match=r"deep.json' is not valid JSON: .* line 1 column 9"):
        report.load_result(path)
    path.write_text("[1, 2]")
    with pytest.raises(ValueError, match="deep.json' holds a JSON list, not an object"):
        report.load_result(path)
    (tmp_path / "status.json").write_text("{")
    with pytest.raises(ValueError, match="status.json"):
        run_folder.read_status(tmp_path)


# -- output paths ------------------------------------------------------------------------
def test_outputs_must_be_regular_files_or_absent(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="'.*pipe' is a FIFO"):
        atomic.write_bytes(fifo, b"x")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)  # still the FIFO
    with pytest.raises(ValueError, match="is a FIFO"):
        atomic.check_writable(fifo)
    with pytest.raises(ValueError, match="is a directory"):
        atomic.write_text(tmp_path, "x")
    # A symbolic link is followed: its target is replaced, the link stays.
    target, link = tmp_path / "target.txt", tmp_path / "link.txt"
    target.write_text("old")
    link.symlink_to(target)
    atomic.write_text(link, "new")
    assert link.is_symlink() and target.read_text() == "new"
    (tmp_path / "to_fifo").symlink_to(fifo)
    with pytest.raises(ValueError, match="to_fifo.*-> .*pipe.*is a FIFO"):
        atomic.write_text(tmp_path / "to_fifo", "x")


def test_a_device_node_is_never_replaced_by_a_result(tmp_path, capsys):
    """As root, a rename over ``/dev/full`` replaced the device with the result file. A
    device node made here (the same device as /dev/full) stays one."""
    node = tmp_path / "full"
    try:
        os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 7))
    except PermissionError:
        pytest.skip("making a device node needs root (CAP_MKNOD)")
    assert main(["evaluate", "--policy", "linear", "--episodes", "1", "--workers", "1",
                 "--out", str(node), "--quiet"]) == 2
    assert "is a character device" in capsys.readouterr().err
    assert stat.S_ISCHR(os.lstat(node).st_mode)
    with pytest.raises(ValueError, match="is a character device"):
        report.write_result(node, {})
    assert stat.S_ISCHR(os.lstat(node).st_mode)


# -- worker pools --------------------------------------------------------------------------
KILLER = '''
import os, signal
from scr_mj.policies.scripted import LinearRobot

class Killer(LinearRobot):
    """Goes straight for the goal, but its worker process dies at the start of case 3."""

    def reset(self, env):
        super().reset(env)
        if env.task.case == 3 and os.getpid() != int(os.environ["PARENT_PID"]):
            os.kill(os.getpid(), signal.SIGKILL)
'''


def test_a_dead_evaluation_worker_stops_the_run_in_one_line(tmp_path):
    (tmp_path / "killer.py").write_text(textwrap.dedent(KILLER))
    out = tmp_path / "r.json"
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "PARENT_PID": "0"}
    proc = subprocess.run([*CLI, "evaluate", "--policy", "killer:Killer", "--episodes", "8",
                           "--workers", "2", "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "was killed by SIGKILL while playing case 3" in lines[0]
    assert not out.exists() and not list(tmp_path.glob(".r.json*"))


def test_a_dead_worker_raises_in_run_episodes(tmp_path, monkeypatch):
    sys.path.insert(0, str(tmp_path))
    (tmp_path / "killer_inproc.py").write_text(textwrap.dedent(KILLER))
    monkeypatch.setenv("PARENT_PID", str(os.getpid()))
    try:
        policy = make_policy("killer_inproc:Killer")
        with pytest.raises(WorkerDied, match=r"worker process \d+ was killed by SIGKILL while "
                                             "playing case 3"):
            run_episodes("circle_crossing", policy, range(6), workers=2, human_time=False)
        # A pool without case 3 still runs.
        assert len(run_episodes("circle_crossing", policy, [4, 5, 6], workers=2)) == 3
    finally:
        sys.path.remove(str(tmp_path))


BATCH_KILLER = '''
import os, signal
from scr_mj.policies.scripted import LinearRobot

class BatchKiller(LinearRobot):
    """Goes straight for the goal, but a worker process dies at its third batched action."""

    calls = 0

    def act_batch(self, observations, env, scenes=None):
        BatchKiller.calls += 1
        if BatchKiller.calls == 3 and os.getpid() != int(os.environ["PARENT_PID"]):
            os.kill(os.getpid(), signal.SIGKILL)
        return super().act_batch(observations, env, scenes)
'''


def test_a_dead_worker_of_the_batched_evaluation_raises_instead_of_waiting(
        tmp_path, monkeypatch):
    """A multiprocessing.Pool would replace the dead worker and wait for its part for ever."""
    sys.path.insert(0, str(tmp_path))
    (tmp_path / "batch_killer.py").write_text(textwrap.dedent(BATCH_KILLER))
    monkeypatch.setenv("PARENT_PID", str(os.getpid()))
    try:
        policy = make_policy("batch_killer:BatchKiller")
        with pytest.raises(WorkerDied, match=r"a worker process died while playing its part "
                                             r"of the batched evaluation \(cases \d"):
            run_episodes("circle_crossing", policy, range(4), workers=2, batch=2,
                         human_time=False)
    finally:
        sys.path.remove(str(tmp_path))


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.exists() else []


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sigkill_of_an_evaluation_worker_at_a_random_moment(seed, tmp_path):
    """An outside SIGKILL of one of two workers, at a seeded moment of a 60-episode run."""
    out = tmp_path / "r.json"
    proc = subprocess.Popen([*CLI, "evaluate", "--policy", "orca", "--episodes", "60",
                             "--workers", "2", "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while len(_children(proc.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        workers = _children(proc.pid)
        assert len(workers) >= 2, "the workers did not start"
        rng = np.random.default_rng(seed)
        delay = rng.uniform(0.5, 5.0)
        time.sleep(delay)
        victim = workers[rng.integers(len(workers))]
        os.kill(victim, signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert f"worker process {victim} was killed by SIGKILL while playing case" in err
    assert not out.exists()
    print(f"\nkilled a worker {delay:.1f} s after both started: {err.strip()}")


# -- killed trainings ----------------------------------------------------------------------
def _run_until_killed(config, out, kill) -> bool:
    """Runs (or resumes) `config` in a forked child that SIGKILLs itself at the moment
    `kill` = (what, n) says: inside the n-th atomic write (its temporary file half-written,
    not renamed) or in the middle of the n-th log row appended. True if it was killed."""
    from scr_mj.training import run as run_module

    what, n = kill
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        try:
            count = {"write": 0, "append": 0}
            write_bytes, append = atomic.write_bytes, run_module.TrainingRun._append

            def killing_write(path, data):
                count["write"] += 1
                if what == "write" and count["write"] == n:
                    target = Path(path)
                    fd, _ = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp",
                                             dir=target.parent)
                    os.write(fd, data[:len(data) // 2])
                    os.kill(os.getpid(), signal.SIGKILL)
                write_bytes(path, data)

            def killing_append(self, name, fields, row):
                count["append"] += 1
                if what == "append" and count["append"] == n:
                    with open(self.out / name, "a") as f:
                        f.write(",".join(str(row[k]) for k in fields)[:7])
                    os.kill(os.getpid(), signal.SIGKILL)
                append(self, name, fields, row)

            atomic.write_bytes = killing_write
            run_module.TrainingRun._append = killing_append
            train(config, out, resume=True, progress=False)
            code = 0
        except BaseException:
            import traceback

            traceback.print_exc()
            code = 1
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert not os.WIFEXITED(status) or os.WEXITSTATUS(status) == 0, "the run failed"
    return os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL


def _same_run(a: Path, b: Path) -> None:
    """Bit-identical weights, and the same logs but for the wall-clock column."""
    assert file_digest(a / "policy.pt") == file_digest(b / "policy.pt")
    for name, fields in ((run_folder.LOG_NAME, run_folder.LOG_FIELDS),
                         (run_folder.VAL_NAME, run_folder.VAL_FIELDS)):
        rows = [[{k: v for k, v in r.items() if k != "elapsed_s"}
                 for r in files.read_csv(folder / name, fields)] for folder in (a, b)]
        assert rows[0] == rows[1], name
    assert sorted(p.name for p in (a / "validated").iterdir()) == \
        sorted(p.name for p in (b / "validated").iterdir())
    assert not list(b.glob(".*.tmp"))


def test_training_killed_at_seeded_moments_resumes_bit_identical(tmp_path):
    config = TrainConfig(policy="sarl", seed=4, **TINY)
    full = tmp_path / "full"
    train(config, full, progress=False)
    rng = np.random.default_rng(22)
    out = tmp_path / "killed"
    # First inside the checkpoint write after the second imitation epoch (so the run resumes
    # in the middle of imitation, with the first epoch's optimiser state), then at seeded
    # writes and log rows.
    kills = [("write", 4), ("write", int(rng.integers(1, 8))),
             ("append", int(rng.integers(1, 4))), ("write", int(rng.integers(1, 8)))]
    for kill in kills:
        assert _run_until_killed(config, out, kill), kill
    train(config, out, resume=True, progress=False)
    _same_run(full, out)


def test_a_run_carried_without_its_memory_in_imitation_draws_the_demonstrations_again(
        tmp_path, capsys):
    """A checkpoint carried to another machine without the replay memory (as `scr-mj sweep
    --export-checkpoints` carries it) in the middle of imitation: the demonstrations are drawn
    again and the run ends bit-identical to an uninterrupted one, instead of skipping the
    rest of imitation for want of data."""
    config = TrainConfig(policy="sarl", seed=4, **TINY)
    full = tmp_path / "full"
    train(config, full, progress=False)
    out = tmp_path / "carried"
    assert _run_until_killed(config, out, ("write", 4))  # after the second imitation epoch
    for memory in out.glob("memory_*.npz"):
        memory.unlink()
    train(config, out, resume=True, progress=False)
    assert "drawing the demonstrations again" in capsys.readouterr().out
    _same_run(full, out)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_training_killed_by_sigkill_at_random_moments_resumes_bit_identical(seed, tmp_path):
    """`scr-mj train` SIGKILLed from outside at 4 seeded moments, resumed each time."""
    settings = tmp_path / "tiny.json"
    settings.write_text(json.dumps(dict(TINY, il_episodes=10, il_epochs=4, episodes=10,
                                        val_every=4, val_episodes=2)))
    args = ["train", "--policy", "sarl", "--config", str(settings), "--quiet"]
    full, out = tmp_path / "full", tmp_path / "killed"
    start = time.monotonic()
    subprocess.run([*CLI, *args, "--out", str(full)], check=True, capture_output=True,
                   timeout=600)
    duration = time.monotonic() - start
    rng = np.random.default_rng(seed)
    killed, moments = 0, []
    for _ in range(4):
        proc = subprocess.Popen([*CLI, *args, "--out", str(out), "--resume"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        moment = rng.uniform(0.2, 1.0) * duration
        try:
            proc.wait(timeout=moment)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            killed += 1
            moments.append(f"{moment:.1f} s")
        else:
            assert proc.returncode == 0, proc.stderr.read()
            moments.append("finished")
    proc = subprocess.run([*CLI, *args, "--out", str(out), "--resume"], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert killed >= 2
    _same_run(full, out)
    print(f"\nuninterrupted run {duration:.1f} s; SIGKILL after {', '.join(moments)}; resumed "
          "to bit-identical weights and logs")


def test_a_checkpoint_missing_its_state_is_named(run_copy):
    path = run_copy / run_folder.CHECKPOINT_NAME
    data = load_torch(path)
    del data["rng"]
    save_torch(path, data)
    with pytest.raises(ValueError, match=r"checkpoint.pt: an incomplete or malformed training "
                                         r"checkpoint \(KeyError: 'rng'\)"):
        _resume(run_copy)


@pytest.mark.slow
def test_training_killed_at_every_write_and_every_log_row_resumes_bit_identical(tmp_path):
    """Each kill point of a tiny run, one at a time: inside every atomic write and in the
    middle of every log row; each killed run, resumed, equals the uninterrupted one."""
    config = TrainConfig(policy="sarl", seed=4, **TINY)
    full = tmp_path / "full"
    train(config, full, progress=False)
    points = []
    for what in ("write", "append"):
        n = 1
        while True:
            out = tmp_path / f"{what}_{n}"
            if not _run_until_killed(config, out, (what, n)):
                break  # the run has fewer such moments: it finished
            train(config, out, resume=True, progress=False)
            _same_run(full, out)
            shutil.rmtree(out)
            points.append(f"{what} {n}")
            n += 1
    assert len(points) >= 20
    print(f"\n{len(points)} kill points, each resumed bit-identical: {', '.join(points)}")


def test_compressed_results_are_written_and_compared_as_plain_ones(run_dir, tmp_path, capsys):
    out = tmp_path / "r.json.gz"
    assert main(["evaluate", "--policy", "orca", "--episodes", "1", "--workers", "1",
                 "--no-human-time", "--out", str(out), "--quiet"]) == 0
    assert out.read_bytes().startswith(files.GZIP_MAGIC)
    assert report.load_result(out)["episodes"] == 1
    capsys.readouterr()
    assert main(["compare", str(run_dir / "r.json"), str(run_dir / "r.json.gz")]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| orca")]
    assert len(rows) == 4 and rows[0] == rows[1]
    # The same data gives the same compressed bytes (no timestamp in the gzip header).
    assert (run_dir / "r.json.gz").read_bytes() == files.encode_json(
        report.load_result(run_dir / "r.json"), "x.json.gz")
