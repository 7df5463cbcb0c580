"""The per-joint velocity law and the reference limiters, as pure functions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from velkin.controller.gains import Gains
from velkin.controller.pid_law import PidState, low_pass_alpha, pid_step, position_pd_effort
from velkin.controller.reference_limits import (
    acceleration_limited,
    limit_reference,
    position_limited,
    scaled_within_acceleration,
    singularity_scale,
    velocity_limited,
)
from velkin.robot.joint_bounds import JointLimits
from velkin.schemas.controller import (
    ACCELERATION_LIMIT,
    POSITION_LIMIT,
    SINGULARITY,
    VELOCITY_LIMIT,
)

GAINS = Gains.make(kp=[50, 20, 10], ki=[0, 0, 0], kd=[0.15, 0, 0], saturation=[20, 20, 20])
INF = math.inf
LIMITS = JointLimits(
    lower=np.array([-INF, -INF, 0.0]),
    upper=np.array([INF, INF, 2.1]),
    velocity=np.array([2.0, 2.0, 10.0]),
    acceleration=np.array([10.0] * 3),
)


def step(
    gains: Gains, state: PidState, reference: tuple[float, ...], velocity: tuple[float, ...]
) -> tuple[tuple[float, ...], PidState]:
    return pid_step(
        gains,
        state,
        reference=reference,
        velocity=velocity,
        feedforward=(0.0, 0.0, 0.0),
        dt_s=0.001,
    )


def test_proportional_action_and_saturation() -> None:
    effort, _ = step(GAINS, PidState.zero(), (0.1, 0.1, 0.1), (0.0, 0.0, 0.0))
    assert effort == pytest.approx((5.0, 2.0, 1.0))
    effort, _ = step(GAINS, PidState.zero(), (10.0, -10.0, 0.0), (0.0, 0.0, 0.0))
    assert effort == (20.0, -20.0, 0.0)


def test_the_derivative_acts_on_the_measurement_so_a_reference_step_gives_no_kick() -> None:
    _, state = step(GAINS, PidState.zero(), (0.0,) * 3, (0.0,) * 3)
    stepped, _ = step(GAINS, state, (0.1, 0.0, 0.0), (0.0,) * 3)
    assert stepped[0] == pytest.approx(50 * 0.1)  # Kp only: no Kd * d(error)/dt spike
    moved, _ = step(GAINS, state, (0.0,) * 3, (0.01, 0.0, 0.0))
    assert moved[0] < 50 * -0.01  # the measured acceleration is braked on top of Kp


def test_the_integral_does_not_wind_up_while_saturated() -> None:
    gains = GAINS.with_values(ki=[100.0, 100.0, 100.0])
    state = PidState.zero()
    for _ in range(1000):
        effort, state = step(gains, state, (10.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert effort[0] == 20.0
    assert state.integral[0] == 0.0, "saturated in the error's direction: no integration"
    effort, state = step(gains, state, (0.0, 0.0, 0.0), (0.01, 0.0, 0.0))
    assert effort[0] < 0, "no stored windup to unwind first"


def test_an_integral_removes_a_steady_error() -> None:
    gains = GAINS.with_values(ki=[0.0, 0.0, 50.0])
    state = PidState.zero()
    for _ in range(2000):
        effort, state = step(gains, state, (0.0, 0.0, 0.01), (0.0, 0.0, 0.0))
    assert effort[2] == pytest.approx(10 * 0.01 + 50 * 0.01 * 2.0, rel=1e-3)


def test_inside_the_deadband_the_previous_effort_is_held() -> None:
    gains = GAINS.with_values(deadband=[0.02, 0.02, 0.02])
    state = PidState.zero(effort=(3.0, 2.0, 1.0))
    effort, _ = step(gains, state, (0.01, 0.0, -0.015), (0.0, 0.0, 0.0))
    assert effort == (3.0, 2.0, 1.0)


@given(st.floats(0.1, 1000.0), st.floats(1e-4, 0.1))
def test_low_pass_alpha_is_a_fraction(cutoff_hz: float, dt_s: float) -> None:
    assert 0.0 < low_pass_alpha(cutoff_hz, dt_s) < 1.0
    assert low_pass_alpha(0.0, dt_s) == 1.0


def test_the_original_position_pd() -> None:
    effort = position_pd_effort(
        kp=(15, 9.5, 491),
        kd=(17, 9.5, 60),
        position=(0.1, 0.0, 1.0),
        velocity=(0.0, 0.0, 0.1),
        target=(0.0, 0.0, 1.00005),
        deadband=1e-4,
    )
    assert effort == pytest.approx((-1.5, 0.0, -6.0))


@given(st.lists(st.floats(-50, 50), min_size=3, max_size=3))
def test_velocity_limiting_scales_the_whole_vector_keeping_its_direction(
    reference: list[float],
) -> None:
    limited = velocity_limited(reference, LIMITS)
    assert all(abs(v) <= limit + 1e-12 for v, limit in zip(limited, LIMITS.velocity, strict=True))
    ratios = [a / b for a, b in zip(limited, reference, strict=True) if abs(b) > 1e-9]
    assert max(ratios, default=1) == pytest.approx(min(ratios, default=1))


def test_acceleration_limiting_moves_at_most_a_dt_per_period() -> None:
    limited = acceleration_limited((1.0, 0.5, 0.0), (0.0, 0.0, 0.0), 0.001, LIMITS)
    assert limited == pytest.approx((0.01, 0.005, 0.0))


VECTORS = st.lists(st.floats(-3, 3), min_size=3, max_size=3)


@given(VECTORS, VECTORS)
@example([0.0, 0.0, -1.0], [0.0, 0.0, 0.01])  # the largest share is 0: the braking's full dt
def test_a_tool_ramp_keeps_to_the_targets_direction_within_the_acceleration_limits(
    target: list[float], previous: list[float]
) -> None:
    """Either a share of the target itself, reached within a dt of acceleration on every
    joint and the largest such share; or, where no share is, the target untouched (for
    acceleration_limited to take on)."""
    dt_s = 0.001
    scaled = scaled_within_acceleration(target, previous, dt_s, LIMITS)
    if scaled == tuple(target):
        return
    shares = [s / t for s, t in zip(scaled, target, strict=True) if abs(t) > 1e-6]
    if not shares:  # a target of (sub)normal specks: its share cannot be read back
        return
    share = shares[0]
    assert 0.0 <= share < 1.0
    assert max(shares) == pytest.approx(min(shares), abs=1e-12), "the target's direction"
    for new, old, rate in zip(scaled, previous, LIMITS.acceleration, strict=True):
        assert abs(new - old) <= rate * dt_s + 1e-12
    # any larger share breaks a limit (at a share of 0 a factor would not be larger)
    larger = [max(share * 1.0001, share + 1e-6) * t for t in target]
    assert any(
        abs(new - old) > rate * dt_s
        for new, old, rate in zip(larger, previous, LIMITS.acceleration, strict=True)
    ), "the largest share"


def test_a_tool_ramp_under_way_is_along_its_target_where_the_change_would_bend_it() -> None:
    """A target that turned a little since the last period: acceleration_limited keeps the
    change's direction, and the reference leans off the target; a share of the target does not."""
    previous, target = (0.05, -0.05, 0.0), (1.0, -1.02, 0.0)
    along = scaled_within_acceleration(target, previous, 0.001, LIMITS)
    assert along[0] / target[0] == pytest.approx(along[1] / target[1])
    assert along[1] == pytest.approx(-0.06)  # joint 2 at its limit, 10 rad/s^2 for 1 ms
    changed = acceleration_limited(target, previous, 0.001, LIMITS)
    assert changed[0] / target[0] != pytest.approx(changed[1] / target[1], rel=1e-4)
    assert scaled_within_acceleration((1.0, 1.0, 0.0), (-1.0, -1.0, 0.0), 0.001, LIMITS) == (
        1.0,
        1.0,
        0.0,
    ), "a reversal: no share is within reach, left to acceleration_limited"


def test_joint3_brakes_before_its_limits_and_never_reaches_them() -> None:
    assert position_limited((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), LIMITS)[2] == 1.0
    near_top = position_limited((0.0, 0.0, 1.0), (0.0, 0.0, 2.1 - 0.003), LIMITS)[2]
    assert 0.0 < near_top < 0.11
    assert position_limited((0.0, 0.0, 1.0), (0.0, 0.0, 2.099), LIMITS)[2] == 0.0
    assert position_limited((0.0, 0.0, -1.0), (0.0, 0.0, 0.001), LIMITS)[2] == 0.0
    assert position_limited((5.0, -5.0, 0.0), (100.0, -100.0, 1.0), LIMITS)[:2] == (5.0, -5.0)


def test_singularity_scaling_only_slows_motion_toward_it() -> None:
    assert singularity_scale(0.5, -1.0) == 1.0
    assert singularity_scale(0.3, -1.0) == 1.0
    assert singularity_scale(0.175, -1.0) == pytest.approx(0.5)
    assert singularity_scale(0.05, -1.0) == 0.0
    assert singularity_scale(0.01, -1.0) == 0.0
    assert singularity_scale(0.01, +1.0) == 1.0, "driving out of a singularity is never slowed"


def test_limit_reference_names_what_acted() -> None:
    reference, active, _ = limit_reference(
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        position=(0.0, 1.0, 1.0),
        manipulability=0.7,
        approach_rate=None,
        dt_s=0.001,
        limits=LIMITS,
    )
    assert reference == (0.0, 0.0, 0.0)
    assert active == []
    reference, active, _ = limit_reference(
        (4.0, 0.0, 0.0),
        (2.0, 0.0, 0.0),
        position=(0.0, 0.1, 1.0),
        manipulability=0.1,
        approach_rate=-1.0,
        dt_s=0.001,
        limits=LIMITS,
    )
    assert active == [SINGULARITY, ACCELERATION_LIMIT]
    reference, active, _ = limit_reference(
        (4.0, 0.0, 0.0),
        (2.0, 0.0, 0.0),
        position=(0.0, 1.0, 1.0),
        manipulability=0.7,
        approach_rate=-1.0,
        dt_s=0.001,
        limits=LIMITS,
    )
    assert active == [VELOCITY_LIMIT]
    assert reference == (2.0, 0.0, 0.0)
    _, active, _ = limit_reference(
        (0.0, 0.0, 1.0),
        (0.0, 0.0, 0.0),
        position=(0.0, 1.0, 2.0995),
        manipulability=0.7,
        approach_rate=None,
        dt_s=0.001,
        limits=LIMITS,
    )
    assert active == [POSITION_LIMIT]
