"""The command line refuses bad arguments with its usage and exit status 2, never a
traceback, and turns a GimbalError into status 2 (the rest of the bad-input catalog is
test_errors.py)."""

import pytest

from gimbal_gym.cli.main import main as cli_main

pytestmark = pytest.mark.filterwarnings("ignore:.*render_mode:UserWarning")


# --- the CLI --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["reproduce", "--out", "x", "--num-envs", "0"], "--num-envs"),
        (["reproduce", "--out", "x", "--num-envs", "many"], "--num-envs"),
        (["reproduce", "--out", "x", "--seconds", "-1"], "--seconds"),
        (["reproduce", "--out", "x", "--seed", "1.5"], "--seed"),
        (["reproduce", "--out", "x", "--num-threads", "0"], "--num-threads"),
        (["reproduce"], "--out"),
        (["no-such-command"], "no-such-command"),
    ],
)
def test_cli_rejects_bad_arguments_with_usage_and_status_2(argv, fragment, capsys):
    with pytest.raises(SystemExit) as info:
        cli_main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err


def _typed_options():
    """(subcommand, option, bad value) for every typed option of every subcommand."""
    import argparse

    from gimbal_gym.cli.main import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for command, parser in sub.choices.items():
        for action in parser._actions:
            name = getattr(action.type, "__name__", "")
            if action.option_strings and name in {"_positive_int", "_positive_float"}:
                yield command, action.option_strings[0], "0"
            if action.option_strings and name in {"int", "float", "_positive_int"}:
                yield command, action.option_strings[0], "x1"


@pytest.mark.parametrize(("command", "option", "value"), list(_typed_options()))
def test_every_typed_cli_option_rejects_bad_values(command, option, value, capsys):
    with pytest.raises(SystemExit) as info:
        cli_main([command, option, value])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert option in err and "Traceback" not in err


def test_cli_turns_a_gimbal_error_into_status_2(tmp_path, capsys):
    code = cli_main(
        [
            "reproduce",
            "--out",
            str(tmp_path),
            "--seed",
            "-1",
            "--no-progress",
            "--no-plots",
            "--num-envs",
            "1",
            "--seconds",
            "0.01",
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "error:" in err and "seed" in err and "Traceback" not in err
