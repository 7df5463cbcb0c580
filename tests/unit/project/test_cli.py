"""Every command's `--help` works and says what the command is (two flags of one command once
shared a name, and its parser could not be built)."""

from __future__ import annotations

import pytest

from velkin.cli import COMMANDS, build_parser, main


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_command_explains_itself(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stopped:
        build_parser([command, "--help"]).parse_args([command, "--help"])
    assert stopped.value.code == 0
    shown = capsys.readouterr().out
    assert f"usage: velkin {command}" in shown
    assert len(shown.splitlines()) > 3


def test_a_mistyped_flag_is_refused_with_the_flag_it_is_closest_to(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as stopped:
        main(["up", "--clok", "lockstep"])
    assert stopped.value.code == 2
    said = capsys.readouterr().err
    assert "usage: velkin up" in said, "the command's own usage, not the top level's"
    assert "unrecognized arguments: --clok (did you mean --clock?) lockstep" in said
