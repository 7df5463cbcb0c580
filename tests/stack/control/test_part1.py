"""The original's Part 1 on a running stack's kinematics service: three forward-kinematics poses
checked against rrbot's closed form (../shared/robot.md, written out here), three inverse calls
whose every solution goes back through FK to its target, and a target out of reach reported as
such; and `velkin scenario part1` printing it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import zenoh
from stacks import run_velkin

from velkin.robot.model import load_robot
from velkin.scenarios.part1_kinematics import UNREACHABLE_M, run_part1
from velkin.stack.up import UpConfig

HOME = (0.0, math.pi / 2, 1.0)


def closed_form(q: list[float]) -> list[float]:
    """rrbot's tool position: x = 0.9 cos q1 + cos(q1 + q2), y likewise with sin, z = q3."""
    q1, q2, q3 = q
    return [0.9 * math.cos(q1) + math.cos(q1 + q2), 0.9 * math.sin(q1) + math.sin(q1 + q2), q3]


def test_part1_poses_and_inverse_calls_check_out(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    model = load_robot()
    figures = run_part1(stack_session, lockstep_stack.namespace, model, HOME)
    assert len(figures.poses) == 3
    assert len({tuple(p.q) for p in figures.poses}) == 3
    for pose in figures.poses:
        assert pose.position == pytest.approx(closed_form(pose.q), abs=1e-12)
        assert model.outside_limits(pose.q) is None
    reachable, out_of_reach = figures.inverse[:2], figures.inverse[2]
    for item, pose in zip(reachable, figures.poses[1:], strict=True):
        assert item.unreachable is None
        assert len(item.solutions) == 2  # elbow up and down
        assert any(np.allclose(s, pose.q, atol=1e-9) for s in item.solutions)
        for solution in item.solutions:
            assert closed_form(solution) == pytest.approx(item.target, abs=1e-9)
        assert max(item.errors_m) < 1e-9
    assert out_of_reach.target == [UNREACHABLE_M, 0.0, 0.0]
    assert out_of_reach.unreachable is not None
    assert "reach" in out_of_reach.unreachable
    assert figures.max_error_m < 1e-9


def test_velkin_scenario_part1_prints_the_table(lockstep_stack: UpConfig) -> None:
    flags = (
        "--namespace",
        lockstep_stack.namespace,
        "--connect",
        lockstep_stack.options.connect[0],
    )
    result = run_velkin("scenario", "part1", *flags)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "Part 1 on rrbot: forward kinematics" in result.stdout
    assert "unreachable" in result.stdout
    assert "largest position error" in result.stdout
