"""The kinematics library: closed form against the generic chain, pybullet and numpy's solvers."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from velkin.robot.chain_kinematics import generic_jacobian
from velkin.robot.elementwise import Singular
from velkin.robot.kinematics import default_kinematics
from velkin.sim.physics import Physics

K = default_kinematics()
RNG = np.random.default_rng(20261212)
CONFIGURATIONS = RNG.uniform([-np.pi, -np.pi, 0.0], [np.pi, np.pi, 2.1], size=(1000, 3))


def angle() -> st.SearchStrategy[float]:
    return st.floats(-np.pi, np.pi, allow_nan=False)


def configuration(*, min_abs_sin_q2: float = 0.0) -> st.SearchStrategy[np.ndarray]:
    return (
        st.tuples(angle(), angle(), st.floats(0.0, 2.1))
        .filter(lambda q: abs(np.sin(q[1])) >= min_abs_sin_q2)
        .map(np.array)
    )


def test_forward_kinematics_and_jacobian_match_pybullet_at_1000_configurations() -> None:
    positions, _ = K.forward_position(CONFIGURATIONS)
    jacobians = K.jacobian(CONFIGURATIONS)
    with Physics() as physics:
        tool = pybullet.getNumJoints(physics.body, physicsClientId=physics.client) - 1
        worst_position = worst_jacobian = 0.0
        for q, position, jacobian in zip(CONFIGURATIONS, positions, jacobians, strict=True):
            physics.reset(q, [0.0, 0.0, 0.0])
            link = pybullet.getLinkState(
                physics.body, tool, computeForwardKinematics=1, physicsClientId=physics.client
            )
            linear, angular = pybullet.calculateJacobian(
                physics.body,
                tool,
                [0.0, 0.0, 0.0],
                q.tolist(),
                [0.0] * 3,
                [0.0] * 3,
                physicsClientId=physics.client,
            )
            worst_position = max(
                worst_position, float(np.max(np.abs(np.array(link[4]) - position)))
            )
            worst_jacobian = max(
                worst_jacobian, float(np.max(np.abs(np.vstack([linear, angular]) - jacobian)))
            )
    assert worst_position < 1e-6
    assert worst_jacobian < 1e-9


def test_tool_frame_sits_at_the_tip_z_equals_q3() -> None:
    position, world_from_tool = K.forward_position([0.3, -0.4, 1.7])
    assert position[2] == pytest.approx(1.7, abs=1e-12)
    assert np.allclose(world_from_tool[:3, 3], position)
    assert np.allclose(world_from_tool[:3, :3] @ world_from_tool[:3, :3].T, np.eye(3))
    assert world_from_tool[2, 2] == pytest.approx(-1.0), (
        "the tool's z axis points out of the tip, down"
    )


def test_closed_form_jacobian_equals_the_generic_column_rule() -> None:
    assert (
        np.max(np.abs(K.jacobian(CONFIGURATIONS) - generic_jacobian(K.model, CONFIGURATIONS)))
        < 1e-12
    )


def test_conditioning_matches_numpy_svd_of_the_generic_jacobian() -> None:
    linear = generic_jacobian(K.model, CONFIGURATIONS)[:, :3, :]
    sigma = np.linalg.svd(linear, compute_uv=False)
    assert np.allclose(K.singular_values(CONFIGURATIONS), sigma, atol=1e-10)
    w = np.sqrt(np.linalg.det(linear @ np.swapaxes(linear, 1, 2)))
    assert np.allclose(K.manipulability(CONFIGURATIONS), w, atol=1e-10)
    assert np.allclose(
        K.manipulability(CONFIGURATIONS), 0.9 * np.abs(np.sin(CONFIGURATIONS[:, 1])), atol=1e-12
    )
    assert np.allclose(K.condition_number(CONFIGURATIONS), sigma[:, 0] / sigma[:, -1], rtol=1e-8)


def test_one_configuration_and_a_batch_agree() -> None:
    q = CONFIGURATIONS[:5]
    for function in (K.jacobian, K.manipulability, K.singular_values, K.condition_number):
        assert np.allclose(np.stack([function(row) for row in q]), function(q))
    rates = RNG.normal(size=(5, 3))
    assert np.allclose(
        np.stack([K.forward_velocity(a, b) for a, b in zip(q, rates, strict=True)]),
        K.forward_velocity(q, rates),
    )
    batch = K.inverse_velocity(q, rates)
    assert np.allclose(
        np.stack([K.inverse_velocity(a, b).qdot for a, b in zip(q, rates, strict=True)]), batch.qdot
    )


def test_one_configurations_forward_kinematics_are_the_batchs_to_the_last_bit() -> None:
    """forward_position has a path of its own for one configuration (the PID's, each period):
    the same arithmetic, so that a run is the same run whichever path computed it."""
    position, transform = K.forward_position(CONFIGURATIONS)
    for row, (p, t) in enumerate(K.forward_position(q) for q in CONFIGURATIONS):
        assert np.array_equal(p, position[row])
        assert np.array_equal(t, transform[row])


def test_one_configuration_on_floats_is_the_batch_path() -> None:
    """The PID's per-period path (scara_floats.py, on Python floats) gives what the batch path
    gives: the tool's position and velocity, the manipulability and both inversions, at 1000
    configurations (the damped one near the singularity too)."""
    rates, velocities = RNG.normal(size=(1000, 3)), RNG.normal(size=(1000, 3))
    near = CONFIGURATIONS.copy()
    near[::2, 1] = RNG.uniform(-0.05, 0.05, size=500)  # half of them inside the damping
    positions = K.forward_position(near)[0]
    tool_velocities = K.forward_velocity(near, rates)[:, :3]
    manipulability = K.manipulability(near)
    damped = K.inverse_velocity(near, velocities).qdot
    exact = K.inverse_velocity(CONFIGURATIONS[1::2], velocities[1::2], method="exact").qdot
    for row, q in enumerate(near):
        at = K.at(q.tolist())
        assert np.allclose(K.tool_position(q.tolist()), positions[row], rtol=0, atol=1e-12)
        assert np.allclose(at.tool_velocity(rates[row].tolist()), tool_velocities[row], atol=1e-12)
        assert at.manipulability == pytest.approx(manipulability[row], rel=1e-12, abs=1e-15)
        assert np.allclose(at.joint_velocity(velocities[row]), damped[row], rtol=1e-9, atol=1e-9)
        if row % 2:
            qdot = at.joint_velocity(velocities[row], method="exact")
            assert np.allclose(qdot, exact[row // 2], rtol=1e-9, atol=1e-9)
    with pytest.raises(Singular, match="is singular"):
        K.at([0.3, 0.0, 1.0]).joint_velocity([0.1, 0.0, 0.0], method="exact")


@settings(max_examples=200, deadline=None)
@given(q=configuration(), qdot=arrays(np.float64, 3, elements=st.floats(-2.0, 2.0)))
def test_jacobian_times_qdot_is_the_time_derivative_of_forward_position(
    q: np.ndarray, qdot: np.ndarray
) -> None:
    step = 1e-6
    ahead, _ = K.forward_position(q + step * qdot)
    behind, _ = K.forward_position(q - step * qdot)
    assert np.allclose(K.forward_velocity(q, qdot)[:3], (ahead - behind) / (2 * step), atol=1e-7)


@settings(max_examples=300, deadline=None)
@given(
    q=configuration(min_abs_sin_q2=0.2), qdot=arrays(np.float64, 3, elements=st.floats(-2.0, 2.0))
)
def test_inverse_velocity_undoes_forward_velocity_away_from_singularities(
    q: np.ndarray, qdot: np.ndarray
) -> None:
    twist = K.forward_velocity(q, qdot)
    for method in ("exact", "damped"):
        solution = K.inverse_velocity(q, twist[:3], method=method)
        assert np.allclose(solution.qdot, qdot, atol=1e-9)
        assert not np.any(solution.damping_m > 0)


@settings(max_examples=300, deadline=None)
@given(q=configuration(min_abs_sin_q2=1e-3))
def test_inverse_position_after_forward_position_returns_q(q: np.ndarray) -> None:
    position, _ = K.forward_position(q)
    solutions, count = K.inverse_position(position)
    assert count == 2

    def distance(solution: np.ndarray) -> float:
        turns = np.abs(np.angle(np.exp(1j * (solution[:2] - q[:2]))))  # angles modulo 2 pi
        return float(max(turns.max(), abs(solution[2] - q[2])))

    assert min(distance(s) for s in solutions) < 1e-7
    for solution in solutions:
        assert np.allclose(K.forward_position(solution)[0], position, atol=1e-9)


@pytest.mark.parametrize(
    ("position", "count"),
    [
        ([0.9, 1.0, 1.0], 2),
        ([1.9, 0.0, 1.0], 1),  # fully stretched: one solution
        ([0.1, 0.0, 0.5], 1),  # fully folded: one solution
        ([2.0, 0.0, 1.0], 0),  # beyond reach
        ([0.05, 0.0, 1.0], 0),  # inside the hole
        ([1.0, 0.5, 2.2], 0),  # above joint 3's travel
        ([1.0, 0.5, -0.1], 0),  # below it
    ],
)
def test_inverse_position_counts_solutions_and_never_returns_nan(
    position: list[float], count: int
) -> None:
    solutions, found = K.inverse_position(position)
    assert found == count
    assert np.all(np.isfinite(solutions))


def test_unreachable_positions_say_why() -> None:
    assert "radius 2 m is outside [0.1, 1.9]" in K.reach_error(np.array([2.0, 0.0, 1.0]))
    assert "z 2.2 m needs q3 = 2.2 m" in K.reach_error(np.array([1.0, 0.5, 2.2]))


def test_inverse_position_batches() -> None:
    solutions, count = K.inverse_position([[0.9, 1.0, 1.0], [3.0, 0.0, 1.0], [1.9, 0.0, 0.2]])
    assert count.tolist() == [2, 0, 1]
    assert solutions.shape == (3, 2, 3)


@pytest.mark.parametrize("q2", [0.0, np.pi, -np.pi])
def test_at_a_singularity_exact_inversion_refuses_and_damped_stays_finite(q2: float) -> None:
    q = [0.4, q2, 1.0]
    with pytest.raises(Singular, match="singular"):
        K.inverse_velocity(q, [0.0, 0.2, 0.0], method="exact")
    solution = K.inverse_velocity(q, [0.0, 0.2, 0.0], method="damped")
    assert np.all(np.isfinite(solution.qdot))
    assert float(solution.damping_m) > 0
    assert np.isinf(K.condition_number(q))


def test_damping_grows_toward_the_singularity_and_vanishes_away_from_it() -> None:
    damping = [
        float(K.inverse_velocity([0.0, q2, 1.0], [0.0, 0.2, 0.0]).damping_m)
        for q2 in (0.5, 0.1, 0.05, 0.01, 0.0)
    ]
    assert damping[0] == 0.0
    assert damping[1:] == sorted(damping[1:])


def test_shapes_that_do_not_fit_are_refused() -> None:
    with pytest.raises(ValueError, match="shape"):
        K.jacobian([1.0, 2.0])
    with pytest.raises(ValueError, match="rows"):
        K.forward_velocity([[0.0, 1.0, 1.0]] * 2, [[0.0, 0.0, 0.0]] * 3)
