"""Every command's `--help` works and says what the command is (two flags of one command once
shared a name, and its parser could not be built)."""

from __future__ import annotations

import pytest

from velkin.cli import COMMANDS, build_parser


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_command_explains_itself(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stopped:
        build_parser([command, "--help"]).parse_args([command, "--help"])
    assert stopped.value.code == 0
    shown = capsys.readouterr().out
    assert f"usage: velkin {command}" in shown
    assert len(shown.splitlines()) > 3
