"""The ``gran-env`` console script: its subcommands and their help, without running anything heavy."""

import pathlib
import subprocess
import sys

import pytest

from gran_env import cli

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit) as done:
        cli.main(["--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: gran-env")
    for name in ("demo", "bench"):
        assert name in out


@pytest.mark.parametrize(("name", "option"), [("bench", "--preset"), ("demo", "--max-steps")])
def test_subcommand_help_is_the_delegated_main_s(name, option, capsys):
    with pytest.raises(SystemExit) as done:
        cli.main([name, "--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: gran-env {name}") and option in out


def test_a_missing_or_unknown_subcommand_is_an_error(capsys):
    for argv in ([], ["train"]):
        with pytest.raises(SystemExit) as done:
            cli.main(argv)
        assert done.value.code == 2
    assert "demo" in capsys.readouterr().err


def test_the_console_script_is_declared_and_runs_as_a_process():
    assert 'gran-env = "gran_env.cli:main"' in (ROOT / "pyproject.toml").read_text()
    res = subprocess.run([sys.executable, "-m", "gran_env.cli", "--help"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "demo" in res.stdout and "bench" in res.stdout
