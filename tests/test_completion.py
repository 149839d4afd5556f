"""Shell completion through the `qnav <command>` dispatch: command names, then Hydra's completion of the config."""

import sys

import pytest

from qnav.cli import COMMANDS
from qnav.cli.completion import complete


@pytest.fixture
def query(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["qnav"])

    def ask(line: str) -> list[str]:
        monkeypatch.setenv("COMP_LINE", line)
        complete("query=bash", COMMANDS)
        return capsys.readouterr().out.split()

    return ask


def test_the_command_names_then_the_commands_config(query):
    assert query("qnav ev") == ["evaluate"]
    assert set(query("qnav ")) == set(COMMANDS)
    assert "scenario=stationary" in query("qnav train scenario=st")
    assert "algo.lr=" in query("qnav train algo.l")


def test_install_completes_the_qnav_program_and_a_bad_request_is_refused(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["/some/bin/qnav"])
    complete("install=bash", COMMANDS)
    assert capsys.readouterr().out.rstrip().endswith("-F hydra_bash_completion qnav")
    with pytest.raises(SystemExit) as end:
        complete("install=tcsh", COMMANDS)
    assert end.value.code == 2 and "install=SHELL" in capsys.readouterr().err
