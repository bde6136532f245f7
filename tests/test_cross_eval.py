"""`scr-mj cross-eval`: the table of policies x human models x reactions, its cell files, the
rerun that reuses them, and bad input."""

import gzip
import json

import pytest

from scr_mj import cli
from scr_mj.evaluation import cross_eval
from scr_mj.evaluation.cross_eval import CrossEvalConfig, cell_path

BASE = ["cross-eval", "--policies", "orca,linear", "--human-models", "orca", "--reactions",
        "yield,hurry", "--episodes",
        "3", "--dynamics", "kinematic", "--workers", "1", "--batch", "3", "--quiet"]


def _cells(out_dir):
    return sorted(p.name for p in (out_dir / "cells").iterdir())


def test_the_table_its_cells_and_a_rerun_that_reuses_them(tmp_path, capsys):
    out_dir = tmp_path / "ce"
    assert cli.main([*BASE, "--out-dir", str(out_dir)]) == 0
    assert "(4 cells evaluated, 0 reused)" in capsys.readouterr().out
    assert _cells(out_dir) == [f"{p}_orca_{r}_kinematic.json.gz" for p in ("linear", "orca")
                               for r in ("hurry", "yield")]
    table = (out_dir / "cross_eval.md").read_text()
    header = next(line for line in table.splitlines() if line.startswith("| policy"))
    assert header == "| policy | orca: yield | orca: hurry |"
    rows = [line for line in table.splitlines() if line.startswith(("| orca ", "| linear "))]
    assert len(rows) == 2 and all(row.count("S ") == 2 and "[" in row for row in rows)
    data = json.loads((out_dir / "cross_eval.json").read_text())
    assert data["config"]["episodes"] == 3 and data["config"]["reactions"] == ["yield", "hurry"]
    cell = data["cells"]["linear"]["orca"]["hurry"]
    assert cell["episodes"] == 3 and len(cell["success_rate"]["ci95"]) == 2
    with gzip.open(out_dir / cell["file"]) as f:
        result = json.load(f)
    assert result["config"]["task_config"]["human_reaction"] == "hurry"
    assert result["success_rate"] == cell["success_rate"]

    # A rerun reuses every cell; a missing cell is evaluated again.
    stamps = {p: p.stat().st_mtime_ns for p in (out_dir / "cells").iterdir()}
    assert cli.main([*BASE, "--out-dir", str(out_dir)]) == 0
    assert "(0 cells evaluated, 4 reused)" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in (out_dir / "cells").iterdir()} == stamps
    cell_path(out_dir, "orca", "orca", "yield", "kinematic").unlink()
    assert cli.main([*BASE, "--out-dir", str(out_dir)]) == 0
    assert "(1 cells evaluated, 3 reused)" in capsys.readouterr().out


def test_a_cell_of_another_configuration_is_not_reused(tmp_path):
    config = CrossEvalConfig(policies=("linear",), reactions=("yield",), episodes=3,
                             dynamics="kinematic")
    result = cross_eval.evaluate_cell(config, "linear", "orca", "yield", workers=1, batch=3)
    path = tmp_path / "cell.json.gz"
    from scr_mj.evaluation import report

    report.write_result(path, result)
    expected = cross_eval._expected(config, "linear", "orca", "yield")
    assert cross_eval.reusable(path, expected) is not None
    for other in (CrossEvalConfig(policies=("linear",), reactions=("yield",), episodes=2,
                                  dynamics="kinematic"),
                  CrossEvalConfig(policies=("linear",), reactions=("yield",), episodes=3,
                                  dynamics="dynamic"),
                  CrossEvalConfig(policies=("linear",), reactions=("yield",), episodes=3,
                                  dynamics="kinematic", human_time=True)):
        assert cross_eval.reusable(path, cross_eval._expected(other, "linear", "orca",
                                                              "yield")) is None
    # another reaction's cell is another task config
    assert cross_eval.reusable(path, cross_eval._expected(config, "linear", "orca",
                                                          "hurry")) is None


@pytest.mark.parametrize(("extra", "message"), [
    (["--reactions", "yield,flee"], "unknown reaction 'flee'"),
    (["--human-models", "orca,social"], "unknown human model 'social'"),
    (["--policies", "orca,pilot"], "unknown policy 'pilot'"),
    (["--reactions", "yield,yield"], "reaction is given twice"),
    (["--reactions", ","], "no reaction given"),
])
def test_bad_lists_are_named_and_nothing_is_written(extra, message, tmp_path, capsys):
    out_dir = tmp_path / "ce"
    assert cli.main([*BASE, "--out-dir", str(out_dir), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("scr-mj cross-eval: error: ") and message in err, err
    assert not out_dir.exists()


@pytest.mark.parametrize(("option", "value"), [("--episodes", "0"), ("--episodes", "501"),
                                               ("--batch", "0"), ("--workers", "x")])
def test_bad_numbers_are_argparse_errors(option, value, tmp_path, capsys):
    assert cli.main([*BASE, "--out-dir", str(tmp_path / "ce"), option, value]) == 2
    assert f"argument {option}: " in capsys.readouterr().err


def test_the_human_models_are_those_the_tasks_accept():
    import scr_mj.tasks

    assert cross_eval.human_models() == tuple(scr_mj.tasks.HUMAN_MODELS)
    assert "orca" in cross_eval.human_models()
    assert CrossEvalConfig(policies=("orca",)).human_models == cross_eval.human_models()


def test_evaluate_takes_the_humans_reaction(tmp_path, capsys):
    out = tmp_path / "r.json"
    argv = ["evaluate", "--policy", "linear", "--episodes", "2", "--dynamics", "kinematic",
            "--workers", "1", "--quiet", "--no-human-time", "--out", str(out)]
    assert cli.main([*argv, "--human-reaction", "yield"]) == 0
    result = json.loads(out.read_text())
    assert result["config"]["task_config"]["human_reaction"] == "yield"
    assert result["config"]["task_kwargs"]["human_reaction"] == "yield"
    capsys.readouterr()
    assert cli.main([*argv, "--human-reaction", "hurry", "--invisible"]) == 2
    err = capsys.readouterr().err
    assert "human_reaction='hurry'" in err and "robot_visible=False" in err
    assert cli.main([*argv, "--human-reaction", "run"]) == 2
    assert "argument --human-reaction: invalid choice: 'run'" in capsys.readouterr().err


def test_demo_says_the_humans_reaction(capsys):
    assert cli.main(["demo", "--dynamics", "kinematic", "--human-reaction", "ignore"]) == 0
    out = capsys.readouterr().out
    assert "robot visible: False, humans' reaction: ignore" in out


def test_result_rows_name_the_humans_reaction():
    from scr_mj.evaluation import report

    def label(**task_kwargs):
        return report.row_label({"config": {"task": "circle_crossing", "policy": {"name": "x"},
                                            "task_kwargs": task_kwargs}})

    assert label() == "x (dynamic, visible)"
    assert label(human_reaction="yield") == "x (dynamic, visible, humans yield)"
    assert label(human_reaction="ignore") == "x (dynamic, invisible)"
    assert label(human_reaction="avoid", dynamics="kinematic") == "x (kinematic, visible)"


def test_the_docs_table_is_the_committed_one():
    """The cross-evaluation rows docs/evaluation.md shows are those of the committed table,
    whose cells are committed too."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    table = (root / "results" / "cross_eval" / "cross_eval.md").read_text()
    docs = (root / "docs" / "evaluation.md").read_text()
    rows = [line for line in docs.splitlines() if line.startswith("| ") and "<br>C " in line]
    assert len(rows) >= 2
    assert [row for row in rows if row not in table] == []
    header = next(line for line in table.splitlines() if line.startswith("| policy"))
    assert header in docs
    data = json.loads((root / "results" / "cross_eval" / "cross_eval.json").read_text())
    for models in data["cells"].values():
        for reactions in models.values():
            for cell in reactions.values():
                assert (root / "results" / "cross_eval" / cell["file"]).is_file()


def test_a_force_model_column_group_plays_force_model_humans(tmp_path, capsys):
    out_dir = tmp_path / "ce"
    args = ["cross-eval", "--policies", "linear", "--human-models", "orca,sfm", "--reactions",
            "avoid", "--episodes", "2", "--dynamics", "kinematic", "--workers", "1", "--quiet",
            "--out-dir", str(out_dir)]
    assert cli.main(args) == 0
    assert "(2 cells evaluated, 0 reused)" in capsys.readouterr().out
    data = json.loads((out_dir / "cross_eval.json").read_text())
    orca, sfm = (data["cells"]["linear"][m]["avoid"] for m in ("orca", "sfm"))
    for cell, model in ((orca, "orca"), (sfm, "sfm")):
        with gzip.open(out_dir / cell["file"]) as f:
            assert json.load(f)["config"]["task_config"]["human_model"] == model
    header = next(line for line in (out_dir / "cross_eval.md").read_text().splitlines()
                  if line.startswith("| policy"))
    assert header == "| policy | orca: avoid | sfm: avoid |"
