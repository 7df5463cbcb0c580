"""Facts that live in two places because the layering forbids an import (velkin.robot imports no
schemas), tied together here; and help texts that take their defaults from the code."""

from __future__ import annotations

import argparse
from collections.abc import Callable

import pytest

from velkin.controller import service
from velkin.controller.profiles import PROFILES, Profile
from velkin.robot import collision, diffik, joint_bounds
from velkin.schemas import controller as msg
from velkin.schemas.kinematics import TWIST_AXES


def test_the_robot_names_the_twist_rows_as_the_wire_does() -> None:
    assert diffik.AXES == TWIST_AXES


def test_the_robot_names_the_limiters_as_the_wire_does() -> None:
    assert joint_bounds.LIMIT_NAMES == (
        msg.POSITION_LIMIT,
        msg.VELOCITY_LIMIT,
        msg.ACCELERATION_LIMIT,
    )
    assert (diffik.SCALED, diffik.SINGULAR, diffik.OFF_DIRECTION) == (
        msg.SCALING,
        msg.SINGULARITY,
        msg.OFF_DIRECTION,
    )
    assert {*joint_bounds.LIMIT_NAMES, diffik.SCALED, diffik.SINGULAR} <= set(msg.LIMITERS)
    assert collision.COLLISION == msg.COLLISION


def _help(flag: str) -> str:
    parser = argparse.ArgumentParser()
    service.add_arguments(parser)
    action = next(a for a in parser._actions if flag in a.option_strings)
    return " ".join(str(action.help).split())


@pytest.mark.parametrize(
    ("flag", "setting"),
    [
        ("--pose-gain-per-s", lambda p: p.pose_gain_per_s),
        ("--rate-hz", lambda p: p.rate_hz),
        ("--derivative-cutoff-hz", lambda p: p.gains.derivative_cutoff_hz),
    ],
)
def test_controller_help_gives_each_profiles_own_default(
    flag: str, setting: Callable[[Profile], float]
) -> None:
    text = _help(flag)
    for name, make in PROFILES.items():
        assert f"{setting(make()):g} for {name}" in text
