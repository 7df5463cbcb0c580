"""Every command's `--help` works and says what the command is (two flags of one command once
shared a name, and its parser could not be built); `--version`; OpenBLAS's and Zenoh's threads."""

from __future__ import annotations

import os
from importlib.metadata import version

import pytest

from velkin.cli import (
    BLAS_THREAD_VARIABLES,
    COMMANDS,
    LOOP_COMMANDS,
    LOOP_ZENOH_RUNTIME,
    build_parser,
    main,
    single_threaded_blas,
    zenoh_pools,
)


@pytest.fixture(autouse=True)
def thread_variables_kept(monkeypatch: pytest.MonkeyPatch) -> None:
    """main() sets OPENBLAS_NUM_THREADS (and ZENOH_RUNTIME in a loop process): each test here
    starts without the variables and leaves the worker's own (the processes it starts later must
    show what velkin sets itself)."""
    for name in (*BLAS_THREAD_VARIABLES, "ZENOH_RUNTIME"):
        monkeypatch.setenv(name, "")  # recorded first, so that the undo puts back what was there
        monkeypatch.delenv(name)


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


def test_version_is_read_when_asked_and_printed_on_stdout(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as stopped:
        main(["--version"])
    assert stopped.value.code == 0
    assert capsys.readouterr().out == f"velkin {version('velkin')}\n"


def test_openblas_runs_on_one_thread_unless_the_environment_says_otherwise(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    single_threaded_blas()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    single_threaded_blas()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "4", "a user's choice is kept"
    for other in BLAS_THREAD_VARIABLES[1:]:
        monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
        monkeypatch.setenv(other, "2")
        single_threaded_blas()
        assert "OPENBLAS_NUM_THREADS" not in os.environ, f"OpenBLAS reads {other} too"
        monkeypatch.delenv(other)


def test_the_loops_processes_run_zenoh_on_one_thread_unless_the_environment_says_otherwise(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    for command in COMMANDS:
        monkeypatch.delenv("ZENOH_RUNTIME", raising=False)
        zenoh_pools(command)
        expected = LOOP_ZENOH_RUNTIME if command in LOOP_COMMANDS else None
        assert os.environ.get("ZENOH_RUNTIME") == expected, command
    monkeypatch.setenv("ZENOH_RUNTIME", "()")
    zenoh_pools("sim")
    assert os.environ["ZENOH_RUNTIME"] == "()", "a user's choice is kept"
