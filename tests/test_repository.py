"""The repository stays light: a size budget for the shipped results and weights, no file
over 2 MiB, per-episode records compressed, run outputs ignored (docs/reliability.md)."""

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Bytes that results/ and scr_mj/pretrained/ may hold together (measured: 8.6 MB, of which
#: 4.1 MB are the two SCR-variant weights the docs cite).
TREE_BUDGET = 10_000_000
#: No tracked file may be larger: 2 MiB (the SCR weights, compressed, are 2.07 MB).
FILE_LIMIT = 2 * 1024 * 1024
SHIPPED = ("results", "scr_mj/pretrained")


def _git(*args) -> str | None:
    try:
        proc = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                              timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return proc.stdout if proc.returncode == 0 else None


def _files(*folders) -> list[Path]:
    """The tracked files (under `folders`), or every file there outside a git checkout."""
    listing = _git("ls-files", "-z", "--", *folders)
    if listing is not None:
        return [ROOT / name for name in listing.split("\0") if name and (ROOT / name).is_file()]
    if not folders:
        pytest.skip("not a git checkout: the tracked files are unknown")
    return [p for folder in folders for p in (ROOT / folder).rglob("*")
            if p.is_file() and "__pycache__" not in p.parts]


def test_results_and_shipped_weights_fit_the_size_budget():
    files = _files(*SHIPPED)
    total = sum(p.stat().st_size for p in files)
    largest = sorted(files, key=lambda p: p.stat().st_size)[-3:]
    assert total <= TREE_BUDGET, (total, [str(p.relative_to(ROOT)) for p in largest])


def test_no_tracked_file_is_over_2_mib():
    large = {str(p.relative_to(ROOT)): p.stat().st_size for p in _files()
             if p.stat().st_size > FILE_LIMIT}
    assert large == {}


def test_per_episode_records_are_stored_compressed():
    """Every result file with its per-episode rows is a .json.gz (read by `scr-mj compare`
    and the tables as it is); no plain copy is left beside it."""
    import json

    files = _files(*SHIPPED)
    plain = [str(p.relative_to(ROOT)) for p in files if p.suffix == ".json"
             and (p.relative_to(ROOT).parts[0] == "results" or p.name.startswith("eval"))
             and "per_episode" in json.loads(p.read_text())]  # not a table's summary
    assert plain == []
    assert len([p for p in files if p.name.endswith(".json.gz")]) >= 20


def _committed_results() -> list[Path]:
    return sorted([*ROOT.glob("results/**/*.json.gz"),
                   *ROOT.glob("scr_mj/pretrained/*/eval*.json.gz")])


#: Task arguments added after the committed results were written: their records lack them, and
#: `TaskConfig.from_dict` gives them their defaults, which do what those tasks did.
LATER_TASK_FIELDS = {"human_reaction", "reaction_params", "human_model", "human_model_params",
                     "human_groups", "human_group_params"}


def test_every_committed_result_records_its_full_task_config():
    """Each committed result file names its task in full (every `TaskConfig` field of its
    time, defaults included, as `build_result` records it) and the task version, so that
    ``TaskConfig.from_dict(config["task_config"])`` rebuilds what it evaluated."""
    import dataclasses

    from scr_mj.evaluation import report
    from scr_mj.tasks import TaskConfig, task_config

    paths = _committed_results()
    assert len(paths) >= 20
    fields = {f.name for f in dataclasses.fields(TaskConfig)}
    for path in paths:
        config = report.load_result(path)["config"]
        name = str(path.relative_to(ROOT))
        assert "task_config" in config and "task_version" in config, name
        kwargs = {k: v for k, v in config["task_kwargs"].items() if k != "random"}
        recorded = set(config["task_config"])
        # Fields added after a file was written are absent from it; their defaults are what
        # the task did then (`TaskConfig.from_dict`).
        assert recorded <= fields and fields - recorded <= LATER_TASK_FIELDS, name
        assert (TaskConfig.from_dict(config["task_config"]).to_dict()
                == task_config(config["task"], **kwargs).to_dict()), name
        assert isinstance(config["task_version"], int), name


def test_shipped_training_logs_are_kept_as_curves():
    files = _files(*SHIPPED)
    assert [p for p in files if p.name.endswith("log.csv")] == []
    assert {p.parent.name for p in files if p.name == "curves.csv"} >= {
        "cadrl", "lstm_rl", "sarl", "sarl_om", "ib", "scr"}


@pytest.mark.parametrize("path", ["sweeps/paper_seeds.carried/sarl/seed1/checkpoint.pt",
                                  "sweeps/paper_seeds.carried/scr/seed2/checkpoint.pt.part001"])
def test_the_checkpoints_a_sweep_carries_are_not_ignored(path):
    if _git("rev-parse", "--is-inside-work-tree") is None:
        pytest.skip("not a git checkout")
    assert _git("check-ignore", "-q", "--no-index", path) is None, path


@pytest.mark.parametrize("path", ["runs/sarl/checkpoint.pt", "checkpoints/scr/checkpoint.pt",
                                  "somewhere/memory_00000042.npz",
                                  "somewhere/validated/policy_01000.pt",
                                  "results/.sarl_dynamic_visible.json.gz.k2j3.tmp"])
def test_run_outputs_are_ignored(path):
    if _git("rev-parse", "--is-inside-work-tree") is None:
        pytest.skip("not a git checkout")
    assert _git("check-ignore", "-q", "--no-index", path) is not None, path
