"""The command line: help on every command and option, options from TrainConfig, the typed
numeric options, the run banner, and fuzzing of the numeric parsers and of config files."""

import argparse
import dataclasses
import json
import math
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scr_mj import cli
from scr_mj.cli import args as cli_args
from scr_mj.training.config import TrainConfig
from scr_mj.validation import Range

FUZZ = settings(max_examples=150, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


def parsers(parser=None, path=()):
    """(command path, parser) of every command and sub-command."""
    parser = parser or cli.build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*path, name), sub
                yield from parsers(sub, (*path, name))


def options(parser):
    return [a for a in parser._actions
            if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))]


def test_every_command_and_option_has_help(capsys):
    commands = list(parsers())
    names = {" ".join(path) for path, _ in commands}
    assert {"demo", "evaluate", "compare", "train", "plot", "paper-tables", "render",
            "interactive", "study", "study serve", "study analyze", "tasks",
            "policies"} <= names
    for path, parser in commands:
        assert parser.description and parser.description.strip(), path
        for action in options(parser):
            assert action.help and action.help.strip(), (path, action.dest)
        # The help formats (lazily listed choices, escaped % signs) and exits 0.
        assert cli.main([*path, "--help"]) == 0
        out = capsys.readouterr().out
        assert parser.description.split()[0] in out


def test_help_shows_defaults(capsys):
    def help_text(*command):
        assert cli.main([*command, "--help"]) == 0
        return " ".join(capsys.readouterr().out.split())

    demo = help_text("demo")
    assert "seeded scene) of the phase (default: 0)" in demo
    assert "(default: circle_crossing)" in demo
    train = help_text("train")
    assert "ORCA demonstration episodes (CrowdNav: 3000) (default: 3000)" in train
    assert "(default: false)" in train and "(default: None)" not in train


def test_building_the_parser_imports_neither_torch_nor_mujoco():
    code = ("import sys\nfrom scr_mj.cli import build_parser\nbuild_parser()\n"
            "print(sorted(m for m in ('torch', 'mujoco', 'dm_control') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_policy_choices_come_from_the_registry(capsys):
    from scr_mj.policies import policy_names

    (evaluate,) = [p for path, p in parsers() if path == ("evaluate",)]
    (policy,) = [a for a in evaluate._actions if a.dest == "policy"]
    assert tuple(policy.choices) == policy_names()
    assert "my_module:Cautious" in policy.choices  # a policy of one's own
    assert cli.main(["evaluate", "--help"]) == 0
    assert ", ".join(policy_names()) in " ".join(capsys.readouterr().out.split())


def test_policies_command_lists_every_policy_with_a_line(capsys):
    from scr_mj.policies import policy_names

    assert cli.main(["policies"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(policy_names())
    for line in lines:
        assert len(line) <= 100 and len(line.split()) > 3, line
        assert line.split()[1] in ("learned", "scripted")


def test_every_train_config_field_is_a_documented_option():
    docs = cli_args.attribute_docs(TrainConfig)
    (train,) = [p for path, p in parsers() if path == ("train",)]
    flags = {s for a in train._actions for s in a.option_strings}
    for field in dataclasses.fields(TrainConfig):
        assert docs.get(field.name), f"TrainConfig.{field.name} has no documentation"
        assert "--" + field.name.replace("_", "-") in flags, field.name


def test_train_options_set_every_field(tmp_path, monkeypatch):
    """A valid value for every option reaches the config; typed options reject bad ones."""
    from scr_mj.training import run as run_module

    built = {}
    monkeypatch.setattr(run_module, "train", lambda config, out, **kw: built.update(c=config))
    values = {"seed": 7, "task": "square_crossing", "human_num": 3, "dynamics": "kinematic",
              "reward": "paper", "il_episodes": 4, "il_epochs": 2, "il_lr": 0.02,
              "il_safety_space": 0.2, "episodes": 5, "rl_lr": 0.002, "batches_per_episode": 3,
              "batch_size": 8, "target_update": 9, "epsilon_start": 0.4, "epsilon_end": 0.2,
              "epsilon_decay": 11, "capacity": 500, "td_targets": "frozen", "val_every": 2,
              "val_episodes": 3, "checkpoint_every": 4, "scr_blend": "paper_eq7",
              "scr_beta": 0.3, "empowerment_every": 5, "scr_bonus": "snapshot",
              "bonus_refresh": 50, "empowerment": "code", "empowerment_precision": "bfloat16",
              "workers": 1, "torch_threads": 1}
    argv = ["train", "--policy", "scr", "--out", str(tmp_path / "r"), "--quiet",
            "--no-robot-visible", "--with-om", "--keep-timeouts"]
    for name, value in values.items():
        argv += ["--" + name.replace("_", "-"), str(value)]
    assert cli.main(argv) == 0
    config = built["c"]
    assert dataclasses.asdict(config) == {**TrainConfig(policy="scr").to_dict(), **values,
                                          "policy": "scr", "robot_visible": False,
                                          "with_om": True, "keep_timeouts": True}


def test_run_banner_shows_only_the_policy_s_settings(tmp_path, monkeypatch, capsys):
    from scr_mj.training import run as run_module

    monkeypatch.setattr(run_module, "train", lambda config, out, **kw: None)
    scr_only = ("scr_blend", "scr_beta", "empowerment_every", "scr_bonus", "bonus_refresh",
                "empowerment", "empowerment_precision")
    for policy, shown in (("sarl", False), ("scr", True)):
        assert cli.main(["train", "--policy", policy, "--out", str(tmp_path / policy),
                         "--quiet"]) == 0
        out = capsys.readouterr().out
        banner = out.split("done:")[0].splitlines()
        assert banner[0] == f"training {policy} into {tmp_path / policy}:"
        assert len(banner) <= 13 and all(len(line) <= 100 for line in banner), banner
        words = set(" ".join(banner).split())
        assert all((name in words) == shown for name in scr_only), (policy, banner)
        assert {"il_episodes", "3000", "rl_lr", "0.001"} <= words
    assert "with_om" not in TrainConfig(policy="scr").summary()  # scr always reads the maps


@pytest.mark.parametrize("argv, flag, value", [
    (["evaluate", "--policy", "orca", "--success-window", "-1"], "--success-window", "-1"),
    (["evaluate", "--policy", "orca", "--success-window", "nan"], "--success-window", "nan"),
    (["evaluate", "--policy", "orca", "--episodes", "0"], "--episodes", "0"),
    (["evaluate", "--policy", "orca", "--episodes", "2.5"], "--episodes", "2.5"),
    (["evaluate", "--policy", "orca", "--workers", "0"], "--workers", "0"),
    (["evaluate", "--policy", "orca", "--first-case", "-3"], "--first-case", "-3"),
    (["evaluate", "--policy", "orca", "--safety-space", "inf"], "--safety-space", "inf"),
    (["evaluate", "--policy", "sarl", "--batch", "0"], "--batch", "0"),
    (["evaluate", "--policy", "sarl", "--batch", "-4"], "--batch", "-4"),
    (["evaluate", "--policy", "sarl", "--batch", "2.5"], "--batch", "2.5"),
    (["evaluate", "--policy", "sarl", "--batch", "many"], "--batch", "many"),
    (["demo", "--case", "-1"], "--case", "-1"),
    (["demo", "--case", "x"], "--case", "x"),
    (["plot", "RUN", "--window", "0"], "--window", "0"),
    (["paper-tables", "--episodes", "501"], "--episodes", "501"),
    (["paper-tables", "--workers", "two"], "--workers", "two"),
    (["paper-tables", "--batch", "0"], "--batch", "0"),
    (["train", "--policy", "sarl", "--il-lr", "-0.1"], "--il-lr", "-0.1"),
    (["train", "--policy", "sarl", "--seed", "-1"], "--seed", "-1"),
    (["train", "--policy", "sarl", "--epsilon-start", "1.5"], "--epsilon-start", "1.5"),
    (["train", "--policy", "sarl", "--batch-size", "1e3"], "--batch-size", "1e3"),
    (["train", "--policy", "sarl", "--val-episodes", "101"], "--val-episodes", "101"),
    (["interactive", "--policy", "orca", "--port", "70000"], "--port", "70000"),
    (["interactive", "--policy", "orca", "--time-limit", "0"], "--time-limit", "0"),
    (["study", "serve", "--policies", "orca,linear", "--seed", "-5"], "--seed", "-5"),
    (["render", "--policy", "orca", "--trail", "inf"], "--trail", "inf"),
    (["render", "--policy", "orca", "--snapshots", "3,nan"], "--snapshots", "nan"),
])
def test_bad_numbers_are_argparse_errors_naming_option_and_value(argv, flag, value, tmp_path,
                                                                  capsys):
    out = tmp_path / ("x.mp4" if argv[0] == "render" else "r.json")
    if argv[0] in ("evaluate", "render"):
        argv = [*argv, "--out", str(out)]
    if argv[0] == "train":
        argv = [*argv, "--out", str(tmp_path / "run")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"scr-mj {' '.join(argv[:2] if argv[0] == 'study' else argv[:1])}: "
                          f"error: argument {flag}: "), err
    assert repr(value) in err, err
    assert list(tmp_path.iterdir()) == []


# -- fuzzing ---------------------------------------------------------------------------------
RANGES = [Range(integer=True, low=1), Range(integer=True, low=0, high=65535), Range(),
          Range(low=0, low_open=True), Range(low=0, high=1), Range(low=1, high=120)]
NUMBER_TEXT = st.one_of(
    st.text(max_size=12),
    st.integers(min_value=-10**6, max_value=10**6).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "-nan", "inf", "Infinity", "1e999", "0x10", "1_000", " 3 ", "", "-0",
                     "True", "9" * 5000]),
)


@FUZZ
@given(text=NUMBER_TEXT, allowed=st.sampled_from(RANGES))
def test_numeric_parsers_accept_exactly_the_numbers_in_range(text, allowed):
    parse = cli_args.numbers(allowed)
    try:
        value = parse(text)
    except argparse.ArgumentTypeError as error:
        assert str(error).startswith(f"expected {allowed.describe()}, got ")
        return
    assert isinstance(value, int if allowed.integer else float)
    assert math.isfinite(value) and allowed.contains(value)
    assert value == (int(text) if allowed.integer else float(text))


@FUZZ
@given(text=NUMBER_TEXT)
def test_numeric_options_never_raise(text, capsys):
    """Whatever a numeric option gets, `main` returns (2 on bad input), never a traceback."""
    code = cli.main(["plot", "no_such_run", f"--window={text}"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("scr-mj plot: error: ")
    assert "Traceback" not in err


FIELDS = [f.name for f in dataclasses.fields(TrainConfig)]
SCALARS = st.one_of(
    st.integers(min_value=-2**70, max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=12),
    st.sampled_from(["sarl", "scr", "cadrl", "dynamic", "kinematic", "frozen", "paper_eq7",
                     "snapshot", "bfloat16", "code"]),
)
VALUES = st.one_of(SCALARS, st.lists(SCALARS, max_size=3),
                   st.dictionaries(st.sampled_from(["a", "b"]), SCALARS, max_size=2))
SETTINGS = st.dictionaries(st.one_of(st.sampled_from(FIELDS), st.sampled_from(["lr", "gamma"])),
                           VALUES, max_size=6)


def toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") \
            if math.isinf(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"


def check_config_file(path, data):
    """Reading `path` (holding `data`) gives a config or a ValueError naming a setting."""
    try:
        config = TrainConfig.from_dict(TrainConfig.read_settings(path), source=str(path))
    except ValueError as error:
        message = str(error)
        assert any(name in message for name in data) or "nothing to train" in message, message
        return
    for name, value in data.items():  # every value given was used as given
        if value is None:  # an optional setting left to the policy's default
            continue
        assert getattr(config, name) == value or (
            isinstance(value, int) and getattr(config, name) == float(value)), name


@FUZZ
@given(data=SETTINGS)
def test_toml_config_files_give_a_config_or_an_error_naming_the_setting(data, tmp_path):
    path = tmp_path / "settings.toml"
    path.write_text("".join(f"{name} = {toml_value(value)}\n" for name, value in data.items()),
                    encoding="utf-8")
    check_config_file(path, data)


@FUZZ
@given(data=st.dictionaries(st.sampled_from(FIELDS), st.one_of(VALUES, st.none()), max_size=6))
def test_json_config_files_give_a_config_or_an_error_naming_the_setting(data, tmp_path):
    path = tmp_path / "settings.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    check_config_file(path, data)


@FUZZ
@given(content=st.one_of(st.binary(max_size=64),
                         st.sampled_from([b"[" * 100_000, b"a = " + b"[" * 100_000,
                                          b"\xff\xfe", b"seed = 1\nseed = 2\n", b"[seed]\n"])),
       suffix=st.sampled_from([".toml", ".json"]))
def test_unreadable_config_files_are_errors_naming_the_file(content, suffix, tmp_path):
    path = tmp_path / f"settings{suffix}"
    path.write_bytes(content)
    try:
        TrainConfig.read_settings(path)
    except ValueError as error:
        assert str(path) in str(error)
