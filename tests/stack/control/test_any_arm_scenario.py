"""The arm scenario on arms velkin was not tuned on, as a user runs it: `velkin up --robot NAME`'s
real processes over Zenoh (lockstep), the tool along +y, then -z holding its orientation, then a
turn in place; the figures the issue asks for."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import pytest
from any_arm_figures import assert_meets_the_figures
from stacks import start_configured_stack

from velkin.robot.selection import RobotChoice
from velkin.scenarios.arm_figures import ArmFigures
from velkin.scenarios.arm_scenario import ArmScenarioConfig, run_arm_scenario
from velkin.stack.launch import free_loopback_port
from velkin.stack.up import UpConfig
from velkin.transport.session import open_session


def run_scenario(robot: str, tmp_path: Path) -> ArmFigures:
    choice = RobotChoice(robot)
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        clock="lockstep",
        robot=choice,
        log_dir=tmp_path / "logs",
    )
    stack, _ = start_configured_stack(config)
    with stack, open_session(config.options) as session:
        return run_arm_scenario(
            session, config.namespace, choice.model(), ArmScenarioConfig(home=choice.home())
        )


# The panda's run is `velkin demo --robot panda`'s (tests/stack/control/test_any_arm_demo.py),
# which checks the same figures from its summary: the same stack and scenario, run once.
@pytest.mark.parametrize("robot", ["iiwa"])
def test_the_arm_scenario_meets_the_figures(robot: str, tmp_path: Path) -> None:
    figures = run_scenario(robot, tmp_path)
    print(f"\n{robot}:\n{figures.table()}")
    assert_meets_the_figures(asdict(figures))
