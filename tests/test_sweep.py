"""`scr_mj.sweep`: the sweep file's checks, the plan's refusals, idempotence, a crash, a killed
sweep that continues, and the Ray backend against the local one (tiny runs only)."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scr_mj.evaluation import report
from scr_mj.sweep import folders, load_sweep, plan, run_sweep
from scr_mj.sweep.spec import SweepFileError

#: A few seconds of training: demonstrations, imitation and RL of a handful of episodes.
TINY = """
[settings]
il_episodes = 2
il_epochs = 1
episodes = 8
batches_per_episode = 2
batch_size = 8
val_every = 2
val_episodes = 1
checkpoint_every = 1
target_update = 2
capacity = 500

[evaluate]
episodes = 2
"""


def write(tmp_path, text, name="sweep.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# -- the sweep file -----------------------------------------------------------------------------
def test_a_sweep_file_expands_policies_seeds_and_listed_settings(tmp_path):
    sweep = load_sweep(write(tmp_path, """
seeds = [0, 1]
[settings]
episodes = 100

[[runs]]
policy = ["sarl", "sarl_om"]

[[runs]]
policy = "scr"
schedule = "scr_fast"
scr_blend = "additive_centered"
scr_beta = [0.1, 0.3]
seeds = [0, 1, 2]
"""))
    assert [r.run_id for r in sweep.runs] == [
        "sarl/seed0", "sarl/seed1", "sarl_om/seed0", "sarl_om/seed1",
        *(f"scr-scr_beta={b}/seed{s}" for b in (0.1, 0.3) for s in range(3))]
    scr = sweep.runs[-1]
    assert scr.seed == 2 and scr.line == 9
    config = scr.train_config(cpus=2)
    assert (config.policy, config.seed, config.episodes, config.scr_beta) == ("scr", 2, 100, 0.3)
    assert (config.empowerment_every, config.scr_bonus) == (10, "snapshot")  # the schedule
    assert (config.workers, config.torch_threads) == (2, 2)
    assert sweep.evaluation.episodes == 500
    assert sweep.evaluation.settings == ("visible", "invisible")


@pytest.mark.parametrize("text, line, needle", [
    ('seeds = [0]\n[[runs]]\npolicy = "sarl"\n\n[[runs]]\npolicy = "sral"\n', 6,
     "unknown policy 'sral' (did you mean 'sarl'?)"),
    ('seeds = [0]\n[[runs]]\npolicy = "scr"\nscr_betta = 0.2\n', 4,
     "'scr_betta' is not a TrainConfig setting (did you mean 'scr_beta'?)"),
    ('seeds = [0]\n[settings]\nepisodez = 3\n[[runs]]\npolicy = "scr"\n', 3,
     "'episodez' is not a TrainConfig setting"),
    ('seeds = [0, "1"]\n[[runs]]\npolicy = "sarl"\n', 1, "seed '1' is not an int"),
    ('[[runs]]\npolicy = "sarl"\nseeds = [0, 1.5]\n', 3, "seed 1.5 is not an int"),
    ('[[runs]]\npolicy = "sarl"\nseeds = [0, 1, 0]\n', 3, "listed twice"),
    ('seeds = [0]\n[[runs]]\npolicy = "sarl"\nepisodes = 10\n\n[[runs]]\nname = "again"\n'
     'policy = "sarl"\nepisodes = 10\n', 6, "duplicates the run of line 2"),
    ('seeds = [0]\n[[runs]]\npolicy = "sarl"\n[[runs]]\npolicy = "sarl"\nepisodes = 5\n', 4,
     "would share the folder 'sarl/seed0'"),
    ('seeds = [0]\n[[runs]]\npolicy = "sarl"\nepisodes = "many"\n', 4,
     "episodes must be an integer >= 0, got 'many'"),
    ('seeds = [0]\n[settings]\nepisodes = 10\n[[runs]]\npolicy = "scr"\n\nscr_beta = 2.0\n', 7,
     "scr_beta must be a number in [0, 1], got 2.0"),
    ('seeds = [0]\n[[runs]]\npolicy = "sarl"\nseed = 3\n', 4, "'seed' is set by the sweep"),
    ('seeds = [0]\n[[runs]]\npolicy = "sarl"\nschedule = "fast"\n', 4, "unknown schedule"),
    ('seeds = [0]\n[evaluate]\nepisodes = 600\n[[runs]]\npolicy = "sarl"\n', 3,
     "episodes must be an int in 1..500"),
    ('seeds = [0]\nrun = 1\n[[runs]]\npolicy = "sarl"\n', 2, "unknown key 'run'"),
    ('[[runs]]\npolicy = "sarl"\n', 1, "no seeds"),
    ('seeds = [\n  0,\n]\n[[runs]]\nname = """a"""\npolicy = "scr"\nscr_beta = [\n  0.1,\n'
     '  3.0,\n]\n', 7, "scr_beta must be a number in [0, 1], got 3.0"),
])
def test_sweep_file_errors_name_the_line(tmp_path, text, line, needle):
    with pytest.raises(SweepFileError) as error:
        load_sweep(write(tmp_path, text))
    assert f"sweep.toml, line {line}: " in str(error.value)
    assert needle in str(error.value)


def test_a_malformed_sweep_file_is_reported_with_its_position(tmp_path):
    with pytest.raises(SweepFileError, match=r"not a valid TOML file: .*line 2"):
        load_sweep(write(tmp_path, 'seeds = [0]\n[[runs]\npolicy = "sarl"\n'))
    with pytest.raises(SweepFileError, match="does not exist"):
        load_sweep(tmp_path / "missing.toml")


# -- the plan -----------------------------------------------------------------------------------
def test_a_folder_made_for_another_run_is_refused(tmp_path):
    sweep = load_sweep(write(tmp_path, 'seeds = [0, 1]\n[[runs]]\npolicy = "sarl"\n'
                             + TINY))
    out = tmp_path / "out"
    other = load_sweep(write(tmp_path, 'seeds = [0]\n[[runs]]\npolicy = "sarl"\n'
                             + TINY.replace("episodes = 8", "episodes = 5"), "other.toml"))
    folders.write_run(folders.run_folder(out, sweep.runs[0]), other.runs[0], other.evaluation)
    with pytest.raises(folders.RunFolderError, match=r"episodes: 5 here, 8 in the sweep"):
        plan(sweep, out)
    # The same for a training config that disagrees, and a folder no sweep made.
    folders.write_run(folders.run_folder(out, sweep.runs[0]), sweep.runs[0], sweep.evaluation)
    config = sweep.runs[0].train_config().to_dict()
    (folders.run_folder(out, sweep.runs[0]) / "config.json").write_text(
        json.dumps({**config, "rl_lr": 0.5}))
    stray = folders.run_folder(out, sweep.runs[1])
    stray.mkdir(parents=True)
    (stray / "notes.txt").write_text("mine")
    with pytest.raises(folders.RunFolderError) as error:
        run_sweep(sweep, out, quiet=True)
    assert "config.json disagrees with the sweep's entry (rl_lr: 0.5 here, 0.001" in str(
        error.value)
    assert "seed1 holds files but no run.json" in str(error.value)
    assert not (out / "sweep.json").exists()  # nothing ran


# -- running ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """Two tiny runs (sarl, seeds 0 and 1) and one that crashes, by the local backend."""
    tmp = tmp_path_factory.mktemp("sweep")
    sweep = load_sweep(write(tmp, 'seeds = [0, 1]\n[[runs]]\npolicy = "sarl"\n' + TINY))
    crash = load_sweep(write(tmp, 'seeds = [7]\n[[runs]]\npolicy = "sarl"\n' + TINY,
                             "crash.toml"))
    out = tmp / "out"
    # Seed 7's folder holds a damaged checkpoint: its training fails when it resumes.
    folder = folders.run_folder(out, crash.runs[0])
    folders.write_run(folder, crash.runs[0], crash.evaluation)
    (folder / "checkpoint.pt").write_bytes(b"not a checkpoint")
    both = type(sweep)(path=sweep.path, runs=sweep.runs + crash.runs,
                       evaluation=sweep.evaluation)
    log = tmp / "driver.log"
    with open(log, "w") as stream:
        code = run_sweep(both, out, cpus=1, stream=stream)
    return {"sweep": sweep, "out": out, "code": code, "log": log.read_text(), "tmp": tmp}


def _hashes(out, run_ids):
    return {r: folders.read_status(out / "runs" / r)["weights_sha256"] for r in run_ids}


def _figures(out, run_ids):
    def strip(result):
        return {k: result[k] for k in ("success_rate", "nav_time", "human_time", "jerk",
                                       "per_episode")}
    return {(r, s): strip(report.load_result(out / "runs" / r / f"test_{s}.json.gz"))
            for r in run_ids for s in ("visible", "invisible")}


def test_a_crash_is_reported_and_the_others_finish(local_sweep):
    out, text = local_sweep["out"], local_sweep["log"]
    assert local_sweep["code"] == 1
    assert "sarl/seed7: FAILED (exit 1)" in text
    assert "checkpoint" in text.split("sarl/seed7: FAILED")[1]  # the log tail names it
    assert "1 of 3 runs failed: sarl/seed7" in text
    assert folders.read_status(out / "runs/sarl/seed7")["state"] == "failed"
    for run_id in ("sarl/seed0", "sarl/seed1"):
        folder = out / "runs" / run_id
        status = folders.read_status(folder)
        assert status["state"] == "done" and status["final"] is True
        assert status["weights_sha256"] == report.file_sha256(folder / "policy.pt")
        for setting in ("visible", "invisible"):
            result = report.load_result(folder / f"test_{setting}.json.gz")
            assert result["episodes"] == 2
            assert result["config"]["training"]["seed"] == int(run_id[-1])
            assert result["config"]["task_kwargs"]["robot_visible"] is (setting == "visible")
    assert "| sarl (dynamic, visible) | 2 |" in (out / "tables.md").read_text()
    assert (out / "table2.png").read_bytes()[:4] == b"\x89PNG"


def test_a_finished_run_is_never_redone(local_sweep, capsys):
    out, sweep = local_sweep["out"], local_sweep["sweep"]
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()
              and "seed7" not in str(p) and p.parent != out}
    assert [p.state for p in plan(sweep, out)] == ["done", "done"]
    assert run_sweep(sweep, out, cpus=1) == 0
    assert "2 runs (2 done)" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


def test_a_killed_sweep_continues_where_it_stopped(local_sweep):
    tmp, out = local_sweep["tmp"], local_sweep["tmp"] / "killed"
    sweep_file = write(tmp, 'seeds = [0]\n[[runs]]\npolicy = "sarl"\n' + TINY, "one.toml")
    command = [sys.executable, "-c", "import sys; from scr_mj.sweep import load_sweep, "
               f"run_sweep; sys.exit(run_sweep(load_sweep({str(sweep_file)!r}), "
               f"{str(out)!r}, cpus=1, quiet=True))"]
    driver = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    # Kill the sweep and its run once the run has checkpointed an RL episode.
    folder = out / "runs/sarl/seed0"
    deadline = time.time() + 600
    while time.time() < deadline and driver.poll() is None:
        if folders.progress(folder).startswith("RL episode"):
            break
        time.sleep(0.1)
    assert driver.poll() is None, "the sweep ended before it could be killed"
    os.killpg(driver.pid, signal.SIGKILL)
    driver.wait()
    assert folders.read_status(folder)["state"] == "training"
    assert [p.state for p in plan(load_sweep(sweep_file), out)] == ["started"]
    code = subprocess.run(command, capture_output=True, text=True)
    assert code.returncode == 0, code.stdout + code.stderr
    # It resumed from its checkpoint, to the weights and results of the uninterrupted run
    # (training is deterministic).
    assert "resumed at stage rl" in (folder / "sweep.log").read_text()
    assert folders.read_status(folder)["state"] == "done"
    assert _hashes(out, ["sarl/seed0"]) == _hashes(local_sweep["out"], ["sarl/seed0"])
    assert _figures(out, ["sarl/seed0"]) == _figures(local_sweep["out"], ["sarl/seed0"])


def test_the_ray_backend_gives_the_local_backends_results(local_sweep):
    pytest.importorskip("ray")
    tmp, local = local_sweep["tmp"], local_sweep["out"]
    out = tmp / "ray"
    assert run_sweep(local_sweep["sweep"], out, backend="ray", address="local", cpus=1,
                     quiet=True) == 0
    runs = ("sarl/seed0", "sarl/seed1")
    assert _hashes(out, runs) == _hashes(local, runs)
    assert _figures(out, runs) == _figures(local, runs)
    rows = [json.loads((o / "summary.json").read_text())["rows"] for o in (out, local)]
    assert rows[0] == rows[1]


def test_the_command_line(local_sweep, tmp_path, capsys, monkeypatch):
    from scr_mj.cli import main

    out, sweep_file = local_sweep["out"], local_sweep["tmp"] / "sweep.toml"
    assert main(["sweep", str(sweep_file), "--out", str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "2 runs (2 done)" in text and "sarl/seed1: done" in text
    bad = write(tmp_path, 'seeds = [0]\n[[runs]]\npolicy = "sarl"\nscr_betta = 1\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "sweep.toml, line 4: 'scr_betta' is not a TrainConfig setting" in (
        capsys.readouterr().err)
    assert not (tmp_path / "x").exists()
    assert main(["sweep", str(sweep_file), "--out", str(out), "--parallel", "2",
                 "--backend", "ray"]) == 2
    # compare: a sweep folder gives the tables over seeds
    assert main(["compare", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| sarl (dynamic, visible) | 2 |" in text and "**Table 2 over seeds**" in text
    assert "Unfinished runs left out" in text and "seed7" in text
    # paper-tables --sweep: the sweep's rows over seeds, the shipped rows of other policies
    results = Path(__file__).resolve().parent.parent / "results"
    for path in results.glob("*_dynamic_*.json.gz"):
        (tmp_path / path.name).write_bytes(path.read_bytes())
    from scr_mj.evaluation import paper_tables

    def shipped_tables(out_dir, **kwargs):
        target = Path(out_dir) / "paper_tables.md"
        target.write_text("the shipped tables\n")
        return target

    monkeypatch.setattr(paper_tables, "paper_tables", shipped_tables)
    assert main(["paper-tables", "--out-dir", str(tmp_path), "--sweep", str(out)]) == 0
    tables = (tmp_path / "seeds" / "tables.md").read_text()
    assert "| sarl (dynamic, visible) | 2 |" in tables  # the sweep's, not the shipped one
    assert "| orca (dynamic, visible, safety_space=0.15) | 1 |" in tables
    assert "| scr (dynamic, visible) | 1 |" in tables
    assert "The paper's claim over seeds: scr (dynamic, visible) against sarl (dynamic, " \
        "visible)" in tables


def test_the_cost_of_a_sweep_and_its_projection(local_sweep):
    from scr_mj.sweep.aggregate import projected_wall, timing

    assert projected_wall([3, 1, 1, 1], 2) == 3  # 3 | 1 + 1 + 1
    assert projected_wall([2, 2, 2], 2) == 4
    assert projected_wall([2, 2, 2], 1) == 6 == projected_wall([2, 2, 2], 0)
    cost = timing([local_sweep["out"]], slots_per_machine=1, machines=(1, 2))
    own = [folders.read_status(local_sweep["out"] / "runs" / r) for r in
           ("sarl/seed0", "sarl/seed1")]
    assert cost["runs"] == 2  # the failed run has no cost
    total = sum(s["train_seconds"] + sum(s["eval_seconds"].values()) for s in own)
    assert cost["run_seconds_sum"] == pytest.approx(total)
    assert cost["projected_wall_seconds"] == {1: pytest.approx(total),
                                              2: cost["longest_run_seconds"]}
    assert 0 < cost["measured_wall_seconds"]
    assert "**Cost.** 2 finished runs" in (local_sweep["out"] / "tables.md").read_text()


# -- the paper's sweep ---------------------------------------------------------------------------
ROOT = Path(__file__).resolve().parents[1]
PAPER_SWEEP = ROOT / "sweeps" / "paper_seeds.toml"
PAPER_POLICIES = ("sarl", "scr", "sarl_om")


def test_the_paper_sweep_trains_each_run_as_its_shipped_seed_0_was_trained():
    """Every setting of each run of sweeps/paper_seeds.toml is the shipped run's
    (scr_mj/pretrained/POLICY/config.json) but the seed and the CPUs (workers, threads). A
    setting the shipped config lacks was added to TrainConfig after that run: the sweep must
    give it its default, which is what training did before the setting existed."""
    from scr_mj.training.config import TrainConfig

    sweep = load_sweep(PAPER_SWEEP)
    # The cheapest first: the local backend trains the runs in this order.
    assert [r.run_id for r in sweep.runs] == [f"{p}/seed{s}" for p in PAPER_POLICIES
                                              for s in (0, 1, 2)]
    assert [r.adopt for r in sweep.runs] == ["shipped", None, None] * 3
    assert (sweep.evaluation.episodes, sweep.evaluation.settings, sweep.evaluation.weights) == (
        500, ("visible", "invisible"), "final")
    assert sweep.evaluation.reuse == (str(ROOT / "results"),)
    defaults = TrainConfig().to_dict()
    for run in sweep.runs:
        shipped = json.loads((ROOT / "scr_mj" / "pretrained" / run.policy / "config.json")
                             .read_text())
        resolved = run.train_config(cpus=2).to_dict()
        assert set(shipped) <= set(resolved), run.run_id
        for name, value in resolved.items():
            if name == "seed":
                assert (shipped[name], value) == (0, run.seed)
            elif name in ("workers", "torch_threads"):
                continue
            elif name in shipped:
                assert value == shipped[name], (run.run_id, name, value, shipped[name])
            else:
                assert value == defaults[name], (run.run_id, name, value)


def test_the_paper_sweep_adopts_the_shipped_runs_with_their_evaluations():
    """Seed 0 of each policy is its shipped run, whose config and final weights pass the
    adoption's checks, and whose shipped evaluations (paper-tables' results) are the sweep's
    own: only sarl_om with the robot invisible is missing, which the sweep evaluates."""
    from scr_mj.sweep import adopt

    sweep = load_sweep(PAPER_SWEEP)
    found = set()
    for run in (r for r in sweep.runs if r.adopt):
        source = adopt.check_source(run, sweep.evaluation)
        assert source == ROOT / "scr_mj" / "pretrained" / run.policy
        for setting in sweep.evaluation.settings:
            path = ROOT / "results" / f"{run.policy}_dynamic_{setting}.json.gz"
            if adopt.reusable(path, source / "policy.pt", setting, sweep.evaluation,
                              "dynamic") is not None:
                found.add((run.policy, setting))
    assert found == {(p, s) for p in PAPER_POLICIES for s in ("visible", "invisible")} - {
        ("sarl_om", "invisible")}
    sarl = ROOT / "scr_mj" / "pretrained" / "sarl" / "policy.pt"
    visible = ROOT / "results" / "sarl_dynamic_visible.json.gz"
    assert adopt.reusable(visible, sarl, "invisible", sweep.evaluation, "dynamic") is None
    assert adopt.reusable(visible, sarl, "visible", sweep.evaluation, "kinematic") is None


# -- runs trained before: adopted as they are ----------------------------------------------------
def _fake_shipped(local_sweep, tmp_path, **changes):
    """A shipped-like folder (scr_mj/pretrained/sarl's files) made of the fixture's seed 0:
    its config without a setting added since (as an older run's), final weights, a status as
    the shipped ones have, and a result file of those weights in a results folder."""
    run = local_sweep["out"] / "runs" / "sarl" / "seed0"
    shipped = tmp_path / "shipped" / "sarl"
    shipped.mkdir(parents=True)
    config = json.loads((run / "config.json").read_text())
    del config["empowerment_precision"]
    config.update(changes)
    (shipped / "config.json").write_text(json.dumps(config))
    for name in ("policy.pt", "val.csv"):
        (shipped / name).write_bytes((run / name).read_bytes())
    (shipped / "status.json").write_text(json.dumps({
        "final": True, "rl_episodes_done": 8, "rl_episodes_scheduled": 8,
        "imitation_epochs_done": 1, "training_wall_clock_h": 0.01}))
    results = tmp_path / "results"
    results.mkdir()
    visible = report.load_result(run / "test_visible.json.gz")
    visible["config"]["training"] = config  # as the shipped weights' evaluation records it
    report.write_result(results / "sarl_dynamic_visible.json.gz", visible)
    # Another seed's evaluation in the same folder: not these weights, never taken.
    decoy = local_sweep["out"] / "runs" / "sarl" / "seed1" / "test_invisible.json.gz"
    (results / "sarl_dynamic_invisible.json.gz").write_bytes(decoy.read_bytes())
    return shipped, results


def _adopting_sweep(tmp_path, seeds="[0, 1]", adopt='{0 = "shipped"}'):
    return load_sweep(write(tmp_path, f'seeds = {seeds}\n[[runs]]\npolicy = "sarl"\n'
                           f'adopt = {adopt}\n' + TINY + 'reuse = ["results"]\n',
                           "adopt.toml"))


def test_a_shipped_run_joins_the_sweep_as_its_seed_0(local_sweep, tmp_path, monkeypatch,
                                                     capsys):
    import shutil

    from scr_mj.sweep import adopt

    shipped, results = _fake_shipped(local_sweep, tmp_path)
    monkeypatch.setattr(adopt, "pretrained_path", lambda name: shipped.parent / name /
                        "policy.pt")
    sweep = _adopting_sweep(tmp_path)
    assert [(r.run_id, r.adopt) for r in sweep.runs] == [("sarl/seed0", "shipped"),
                                                         ("sarl/seed1", None)]
    out = tmp_path / "out"
    shutil.copytree(local_sweep["out"] / "runs" / "sarl" / "seed1", out / "runs/sarl/seed1")
    assert run_sweep(sweep, out, cpus=1, dry_run=True) == 0
    assert f"sarl/seed0: new (adopts {shipped})" in capsys.readouterr().out
    assert run_sweep(sweep, out, cpus=1) == 0
    assert "sarl/seed0: adopted from" in capsys.readouterr().out
    folder = out / "runs" / "sarl" / "seed0"
    status = folders.read_status(folder)
    assert status["state"] == "done" and status["adopted"]["from"] == str(shipped)
    assert status["adopted"]["results"] == {"visible": str(results /
                                                          "sarl_dynamic_visible.json.gz")}
    assert (folder / "policy.pt").read_bytes() == (shipped / "policy.pt").read_bytes()
    # The visible evaluation is the shipped one; the invisible one the sweep made.
    assert (folder / "test_visible.json.gz").read_bytes() == (
        results / "sarl_dynamic_visible.json.gz").read_bytes()
    invisible = report.load_result(folder / "test_invisible.json.gz")
    assert invisible["config"]["weights_content_sha256"] == status["weights_content_sha256"]
    assert invisible["config"]["training"] == json.loads((shipped / "config.json").read_text())
    assert status["eval_seconds"].keys() == {"invisible"}
    # One row per setting with both seeds, though seed 0's config lacks a newer setting.
    tables = (out / "tables.md").read_text()
    assert "| sarl (dynamic, visible) | 2 |" in tables
    assert "| sarl (dynamic, invisible) | 2 |" in tables
    assert "1 finished runs" in tables and "1 adopted run(s)" in tables
    # Done: nothing is adopted or evaluated again.
    stamps = {p: p.stat().st_mtime_ns for p in folder.iterdir()}
    assert run_sweep(sweep, out, cpus=1) == 0
    assert {p: p.stat().st_mtime_ns for p in folder.iterdir() if p.name != "status.json"} == {
        p: t for p, t in stamps.items() if p.name != "status.json"}
    # An adoption cut short (killed before the weights and status were copied) is done
    # again, never trained.
    (folder / "status.json").unlink()
    (folder / "policy.pt").unlink()
    assert [p.state for p in plan(sweep, out)] == ["started", "done"]
    assert run_sweep(sweep, out, cpus=1) == 0
    assert folders.read_status(folder)["state"] == "done"
    assert "demonstrations" not in (folder / "sweep.log").read_text()
    assert (folder / "policy.pt").read_bytes() == (shipped / "policy.pt").read_bytes()


def test_an_adopted_run_trained_otherwise_is_refused(local_sweep, tmp_path, monkeypatch):
    from scr_mj.sweep import adopt

    shipped, _ = _fake_shipped(local_sweep, tmp_path, rl_lr=0.5)
    monkeypatch.setattr(adopt, "pretrained_path", lambda name: shipped.parent / name /
                        "policy.pt")
    out = tmp_path / "out"
    with pytest.raises(folders.RunFolderError, match=r"sarl/seed0 adopts .*shipped/sarl, whose "
                       r"config.json disagrees .*rl_lr: 0.5 here, 0.001 in the sweep"):
        run_sweep(_adopting_sweep(tmp_path), out, cpus=1)
    assert not out.exists()  # before anything ran
    (shipped / "config.json").write_text(json.dumps(
        {**json.loads((shipped / "config.json").read_text()), "rl_lr": 0.001}))
    (shipped / "status.json").write_text(json.dumps({"final": False, "rl_episodes_done": 3}))
    with pytest.raises(folders.RunFolderError, match="weights are not final"):
        plan(_adopting_sweep(tmp_path), out)
    for adopt_text, needle in (('{2 = "shipped"}', "seed '2', which is not one of the run's "
                                "seeds [0, 1]"),
                               ('{0 = "nowhere"}', "seed 0's folder 'nowhere' does not exist")):
        with pytest.raises(SweepFileError, match=re.escape("adopt.toml, line 4: adopt")
                           + ".*" + re.escape(needle)):
            _adopting_sweep(tmp_path, adopt=adopt_text)


# -- carrying runs to another machine -------------------------------------------------------------
def test_a_run_carried_to_another_machine_goes_on_from_its_checkpoint(local_sweep, tmp_path):
    """A run killed in training is exported (checkpoint and logs, no replay memory, no file
    over the limit) beside a finished one, restored into a fresh sweep folder, and goes on
    from its checkpoint there: its imitation and RL episodes so far are not redone."""
    import shutil

    from scr_mj import run_folder
    from scr_mj.sweep import carry

    sweep_file = write(tmp_path, 'seeds = [0, 3]\n[[runs]]\npolicy = "sarl"\n' + TINY,
                       "carry.toml")
    sweep = load_sweep(sweep_file)
    here, there = tmp_path / "here", tmp_path / "there"
    shutil.copytree(local_sweep["out"] / "runs/sarl/seed0", here / "runs/sarl/seed0")
    command = [sys.executable, "-c", "import sys; from scr_mj.sweep import load_sweep, "
               f"run_sweep; sys.exit(run_sweep(load_sweep({str(sweep_file)!r}), "
               f"{str(here)!r}, cpus=1, quiet=True))"]
    driver = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    folder = here / "runs/sarl/seed3"
    deadline = time.time() + 600
    while time.time() < deadline and driver.poll() is None:
        if folders.progress(folder).startswith("RL episode"):
            break
        time.sleep(0.1)
    assert driver.poll() is None, "the sweep ended before it could be killed"
    os.killpg(driver.pid, signal.SIGKILL)
    driver.wait()
    assert [p.state for p in plan(sweep, here)] == ["done", "started"]

    dest = tmp_path / "carried"
    manifest = carry.export_runs(sweep, here, dest, limit=300_000)
    assert set(manifest["runs"]) == {"sarl/seed0", "sarl/seed3"}
    names = {p.relative_to(dest).as_posix(): p.stat().st_size for p in dest.rglob("*")
             if p.is_file()}
    assert max(names.values()) <= 300_000
    assert not [n for n in names if n.endswith(("checkpoint.pt", ".npz")) or "validated" in n]
    assert "sarl/seed3/checkpoint.pt.part001" in names  # cut into pieces
    assert "sarl/seed0/policy.pt.part001" in names and "sarl/seed0/test_visible.json.gz" in names
    carried_rows = run_folder.read_log(folder / "log.csv")

    assert carry.restore_runs(dest, there) == {"sarl/seed0": "restored",
                                               "sarl/seed3": "restored"}
    assert [p.state for p in plan(sweep, there)] == ["done", "started"]
    assert carry.restore_runs(dest, there)["sarl/seed3"] == "kept"
    assert run_sweep(sweep, there, cpus=1, quiet=True) == 0
    moved = there / "runs/sarl/seed3"
    text = (moved / "sweep.log").read_text()
    assert "resumed at stage" in text and "continuing with an empty replay memory" in text
    assert "demonstrations" not in text  # the imitation is not redone
    episode = int(re.search(r"resumed at stage rl, imitation epoch 1, RL episode (\d+)",
                            text).group(1))
    rows = run_folder.read_log(moved / "log.csv")
    resumed = [(r["stage"], int(r["index"])) for r in rows]
    assert resumed == [("il", 0), *(("rl", i) for i in range(8))]  # each once, in order
    assert rows[:1 + episode] == carried_rows[:1 + episode]  # kept, not trained again
    assert float(rows[1 + episode]["elapsed_s"]) >= float(rows[episode]["elapsed_s"])
    status = folders.read_status(moved)
    assert status["state"] == "done" and status["attempts"] == 2
    # The finished run was not run again, and its compressed weights are the same weights.
    assert not (there / "runs/sarl/seed0/sweep.log").exists()
    assert folders.read_status(there / "runs/sarl/seed0")["weights_content_sha256"] == (
        folders.weights_content_hash(here / "runs/sarl/seed0/policy.pt"))
    # A damaged piece is named, and nothing of its run is written.
    piece = dest / "sarl/seed3/checkpoint.pt.part000"
    piece.write_bytes(b"x" + piece.read_bytes()[1:])
    with pytest.raises(ValueError, match=r"sarl/seed3/checkpoint.pt: not the file exported"):
        carry.restore_runs(dest, tmp_path / "elsewhere")
    assert not (tmp_path / "elsewhere/runs/sarl/seed3").exists()
