"""A scenario takes its robot from the stack's simulator (sim/robot), refuses in one line a
--robot that is not the simulator's, and leaves a lockstep stack running as it was whenever it
fails: a scenario that failed after it had stood the simulation (a refused reset) left the stack
standing at its until_s, every later command accepted and nothing moving."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from stacks import run_velkin, stack_flags, start_configured_stack

from velkin.robot.selection import RobotChoice
from velkin.schemas import sim
from velkin.stack.launch import free_loopback_port
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import open_session


@pytest.fixture(scope="module")
def panda_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[UpConfig]:
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        robot=RobotChoice("panda"),
        clock="lockstep",
        log_dir=tmp_path_factory.mktemp("panda") / "logs",
    )
    stack, config = start_configured_stack(config)
    with stack:
        yield config


def running_freely(config: UpConfig) -> tuple[float | None, float, float]:
    """The simulator's until_s, and its simulation time at two looks a period apart or more."""
    with open_session(config.options) as session:
        first = call(session, config.namespace, sim.STATUS, sim.SimStatusRequest())
        later = first
        while later.seq <= first.seq + 10:  # it steps on (a standing one never gets there)
            later = call(session, config.namespace, sim.STATUS, sim.SimStatusRequest())
    return later.until_s, first.sim_time_s, later.sim_time_s


def test_without_robot_flags_the_scenario_runs_the_simulators_arm(panda_stack: UpConfig) -> None:
    result = run_velkin("scenario", "arm", "--json", *stack_flags(panda_stack), timeout_s=300)
    assert result.returncode == 0, result.stderr[-3000:]
    figures = json.loads(result.stdout[result.stdout.index("{") :])
    assert figures["robot"] == "panda"
    assert len(figures["joints"]) == 7
    assert figures["linear_rms_mm_s"] < 1.0


def test_a_robot_that_is_not_the_simulators_is_one_line_and_the_stack_runs_on(
    panda_stack: UpConfig,
) -> None:
    result = run_velkin("scenario", "task3", "--robot", "rrbot", *stack_flags(panda_stack))
    assert result.returncode == 2, result.stderr[-3000:]
    said = [line for line in result.stderr.splitlines() if line.startswith("velkin scenario:")]
    assert len(said) == 1, result.stderr[-3000:]
    assert "'panda'" in said[0]
    assert "start both with the same --robot" in said[0]
    assert "Traceback" not in result.stderr
    until_s, before, after = running_freely(panda_stack)
    assert until_s is None
    assert after > before


def test_a_refused_start_fails_in_one_line_and_gives_the_stack_back_running(
    tmp_path: Path,
) -> None:
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}", clock="lockstep", log_dir=tmp_path
    )
    stack, config = start_configured_stack(config)
    with stack:
        result = run_velkin(
            "scenario", "task3", "--start-q", "0,0,5", *stack_flags(config)
        )  # joint 3's limit is 2.1 m: the reset after the stand is refused
        assert result.returncode == 1, result.stderr[-3000:]
        said = [line for line in result.stderr.splitlines() if line.startswith("velkin scenario:")]
        assert said == [
            "velkin scenario: the stack refused: joint3 = 5.0 is outside its limits [0.0, 2.1]; "
            "no figures"
        ], result.stderr[-3000:]
        assert "Traceback" not in result.stderr
        until_s, before, after = running_freely(config)
        assert until_s is None, "the stand it took is given back"
        assert after > before
