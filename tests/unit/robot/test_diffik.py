"""Differential IK (velkin.robot.diffik) on a real 7-joint arm, the Franka Panda of pybullet_data
(Jacobians and forward kinematics by Pinocchio), and on rrbot's 3 joints: exact where the twist
is reachable, scaled along its direction where not, within every limit, free rows free, least
squares with more rows than joints, bounded at singularities."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pybullet_data
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from velkin.controller.profiles import DEFAULT_ACCELERATION_LIMITS
from velkin.robot import diffik
from velkin.robot.elementwise import Singular
from velkin.robot.joint_bounds import JointLimits
from velkin.robot.kinematics import default_kinematics

Array = np.ndarray[Any, np.dtype[np.float64]]
PANDA_ACCELERATION = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)  # rad/s^2, Franka's datasheet
READY = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])  # well-conditioned: sigma_min 0.21
POSITION_ROWS = ("vx", "vy", "vz")
DT_S = 0.01
RRBOT = default_kinematics()
RRBOT_Q = np.array([0.3, 1.2, 0.5])
RRBOT_LIMITS = JointLimits(
    np.array(RRBOT.model.position_lower),
    np.array(RRBOT.model.position_upper),
    np.array(RRBOT.model.velocity_limits),
    np.array(DEFAULT_ACCELERATION_LIMITS),
    tuple(RRBOT.model.joint_names),
)


@dataclass(frozen=True)
class Panda:
    """The Panda's tool frame (panda_grasptarget) by Pinocchio, fingers locked."""

    pin: Any
    model: Any
    data: Any
    frame: int
    limits: JointLimits

    def jacobian(self, q: Array) -> Array:
        self.pin.computeJointJacobians(self.model, self.data, q)
        self.pin.framesForwardKinematics(self.model, self.data, q)
        world = self.pin.LOCAL_WORLD_ALIGNED
        return np.array(self.pin.getFrameJacobian(self.model, self.data, self.frame, world))

    def pose(self, q: Array) -> tuple[Array, Array]:
        self.pin.framesForwardKinematics(self.model, self.data, q)
        placement = self.data.oMf[self.frame]
        return np.array(placement.translation), np.array(placement.rotation)


@pytest.fixture(scope="module")
def panda() -> Panda:
    import pinocchio as pin

    full = pin.buildModelFromUrdf(
        str(Path(pybullet_data.getDataPath()) / "franka_panda/panda.urdf")
    )
    fingers = [full.getJointId(f"panda_finger_joint{i}") for i in (1, 2)]
    model = pin.buildReducedModel(full, fingers, pin.neutral(full))
    limits = JointLimits(
        model.lowerPositionLimit,
        model.upperPositionLimit,
        model.velocityLimit,
        np.array(PANDA_ACCELERATION),
        tuple(model.names[1:]),
    )
    return Panda(pin, model, model.createData(), model.getFrameId("panda_grasptarget"), limits)


def rows_of(axes: tuple[str, ...]) -> list[int]:
    return [diffik.AXES.index(a) for a in axes]


def steady(jacobian: Array, twist: Array, axes: tuple[str, ...]) -> Array:
    """The least-squares joint velocity of the twist: the arm already moving as asked."""
    rows = rows_of(axes)
    return np.asarray(np.linalg.lstsq(jacobian[rows], twist[rows], rcond=None)[0])


def perpendicular(achieved: Array, commanded: Array) -> float:
    """|achieved off the commanded direction| / |commanded|."""
    unit = commanded / np.linalg.norm(commanded)
    return float(np.linalg.norm(achieved - (achieved @ unit) * unit) / np.linalg.norm(commanded))


def panda_cases(panda: Panda) -> list[tuple[Array, Array, tuple[str, ...], JointLimits]]:
    twist = np.array([0.03, -0.02, 0.025, 0.05, -0.04, 0.03])
    return [
        (panda.jacobian(READY), twist, diffik.AXES, panda.limits),
        (panda.jacobian(READY), twist, POSITION_ROWS, panda.limits),
        (RRBOT.jacobian(RRBOT_Q), twist, POSITION_ROWS, RRBOT_LIMITS),
    ]


@pytest.mark.parametrize("case", [0, 1, 2], ids=["panda 6 rows", "panda 3 rows", "rrbot 3 rows"])
def test_an_achievable_twist_is_met_exactly_by_the_least_norm_answer(
    panda: Panda, case: int
) -> None:
    jacobian, twist, axes, limits = panda_cases(panda)[case]
    q = READY if limits is panda.limits else RRBOT_Q
    prev = steady(jacobian, twist, axes)
    solution = diffik.solve_qp(diffik.Problem(jacobian, twist, axes, q, prev, DT_S, limits))
    assert solution.scale == 1.0
    assert np.max(np.abs(solution.residual)) < 1e-12
    assert solution.active == ()
    assert np.max(np.abs(solution.qdot - prev)) < 1e-12  # the pseudo-inverse's least norm


@pytest.mark.parametrize("moving", [False, True], ids=["from rest", "at speed"])
@pytest.mark.parametrize("case", [0, 1, 2], ids=["panda 6 rows", "panda 3 rows", "rrbot 3 rows"])
def test_an_over_fast_twist_is_scaled_along_its_direction(
    panda: Panda, case: int, moving: bool
) -> None:
    jacobian, twist, axes, limits = panda_cases(panda)[case]
    q, along = (READY if limits is panda.limits else RRBOT_Q), steady(jacobian, twist, axes)
    ratio = float(np.max(np.abs(along) / limits.velocity))
    fast = 3.0 / ratio * twist  # three times what the velocity limits allow
    prev = along / ratio if moving else np.zeros(len(q))  # at speed: at the velocity limits
    solution = diffik.solve_qp(diffik.Problem(jacobian, fast, axes, q, prev, DT_S, limits))
    commanded = fast[rows_of(axes)]
    achieved = jacobian[rows_of(axes)] @ solution.qdot
    assert 0.0 < solution.scale < 1.0
    assert diffik.SCALED in solution.active
    assert perpendicular(achieved, commanded) < 1e-9
    assert np.linalg.norm(achieved - solution.scale * commanded) < 1e-9 * np.linalg.norm(commanded)
    limit = "velocity_limit" if moving else "acceleration_limit"
    assert any(name.startswith(limit) for name in solution.active), solution.active


@pytest.mark.parametrize("approach", ["at the limit", "fast toward it"])
def test_a_joint_at_or_near_its_position_limit_is_not_driven_past_it(
    panda: Panda, approach: str
) -> None:
    limits, q, prev = panda.limits, READY.copy(), np.zeros(7)
    q[1] = limits.lower[1] + (0.001 if approach == "at the limit" else 0.03)
    if approach != "at the limit":
        prev[1] = -limits.velocity[1]  # 2.175 rad/s toward its lower limit
    jacobian = panda.jacobian(q)
    twist = jacobian @ np.eye(7)[1] * -0.5  # what joint 2 toward its limit does to the tool
    solution = diffik.solve_qp(diffik.Problem(jacobian, twist, diffik.AXES, q, prev, DT_S, limits))
    speed = solution.qdot[1]
    assert q[1] + speed * DT_S >= limits.lower[1] - 1e-12
    if approach == "at the limit":
        assert speed >= -1e-12  # within its margin: not a step further
    else:  # braking at half its acceleration limit from the next period stops it in time
        assert (
            q[1] + speed * DT_S - speed**2 / (2 * 0.5 * limits.acceleration[1]) >= limits.lower[1]
        )
    assert "position_limit:panda_joint2" in solution.active


def test_a_prismatic_joint_at_its_end_stop_is_held_there() -> None:
    q = np.array([0.3, 1.2, RRBOT_LIMITS.upper[2] - 0.002])  # at its margin
    twist = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    problem = diffik.Problem(
        RRBOT.jacobian(q), twist, POSITION_ROWS, q, np.zeros(3), DT_S, RRBOT_LIMITS
    )
    solution = diffik.solve_qp(problem)
    assert solution.qdot[2] <= 1e-12
    assert "position_limit:joint3" in solution.active


def test_velocity_and_acceleration_limits_hold_and_are_named(panda: Panda) -> None:
    jacobian, twist = panda.jacobian(READY), np.array([1.0, -0.6, 0.8, 2.0, -1.5, 1.0])
    problem = diffik.Problem(jacobian, twist, diffik.AXES, READY, np.zeros(7), DT_S, panda.limits)
    solution = diffik.solve_qp(problem)
    step = panda.limits.acceleration * DT_S
    assert np.all(np.abs(solution.qdot) <= step + 1e-9)
    named = [n for n in solution.active if n.startswith("acceleration_limit:")]
    assert named
    for name in named:
        joint = panda.limits.names.index(name.split(":")[1])
        assert abs(abs(solution.qdot[joint]) - step[joint]) < 1e-9
    lower, upper, velocity = panda.limits.lower, panda.limits.upper, panda.limits.velocity
    unlimited = JointLimits(lower, upper, velocity, np.full(7, np.inf))  # no acceleration
    solution = diffik.solve_qp(
        diffik.Problem(jacobian, twist, diffik.AXES, READY, np.zeros(7), DT_S, unlimited)
    )
    assert np.all(np.abs(solution.qdot) <= unlimited.velocity + 1e-9)
    at_limit = np.abs(np.abs(solution.qdot) - unlimited.velocity) < 1e-9
    assert at_limit.any()
    assert {f"velocity_limit:joint{j + 1}" for j in np.flatnonzero(at_limit)} <= set(
        solution.active
    )


def test_free_rows_are_free_and_the_redundancy_is_used(panda: Panda) -> None:
    jacobian, twist = panda.jacobian(READY), np.array([0.25, 0.1, -0.15, 0.0, 0.0, 0.0])
    ignored = twist + np.array([0.0, 0.0, 0.0, 5.0, -5.0, 5.0])  # on the free rows
    slow_elbow = JointLimits(
        panda.limits.lower,
        panda.limits.upper,
        np.r_[2.175, 2.175, 2.175, 0.1, 2.61, 2.61, 2.61],
        np.full(7, np.inf),
        panda.limits.names,
    )
    results = {}
    for method in ("qp", "damped"):
        for name, command in (("twist", twist), ("ignored", ignored)):
            problem = diffik.Problem(
                jacobian, command, POSITION_ROWS, READY, np.zeros(7), DT_S, slow_elbow
            )
            results[method, name] = diffik.SOLVERS[method](problem)
    qp, damped = results["qp", "twist"], results["damped", "twist"]
    assert np.max(np.abs(qp.qdot - results["qp", "ignored"].qdot)) < 1e-12
    assert qp.scale > 0.99  # all but what e |z|^2 costs: the null space takes the elbow's share
    assert damped.scale < 0.5
    assert np.linalg.norm(jacobian[:3] @ qp.qdot - qp.scale * twist[:3]) < 1e-12
    assert np.linalg.norm(jacobian[3:] @ qp.qdot) > 0.01  # the orientation was left free


def test_the_posture_moves_the_null_space_only(panda: Panda) -> None:
    jacobian, twist = panda.jacobian(READY), np.array([0.05, 0.0, -0.05, 0.0, 0.0, 0.0])
    target = READY + 0.2 * np.array([0.4, -0.3, 0.5, 0.3, -0.4, 0.2, 0.3])  # no limit binds
    for axes in (diffik.AXES, POSITION_ROWS):
        prev = steady(jacobian, twist, axes)
        plain = diffik.Problem(jacobian, twist, axes, READY, prev, DT_S, panda.limits)
        leaning = diffik.Problem(
            jacobian,
            twist,
            axes,
            READY,
            prev,
            DT_S,
            panda.limits,
            posture=diffik.Posture(target, 1e-2),
        )
        without, with_posture = diffik.solve_qp(plain), diffik.solve_qp(leaning)
        drift = with_posture.qdot - without.qdot
        assert with_posture.scale == 1.0
        assert np.max(np.abs(jacobian[rows_of(axes)] @ drift)) < 1e-12
        null = np.linalg.svd(jacobian[rows_of(axes)])[2][len(axes) :].T
        share = 1e-2 / (1e-2 + leaning.nullspace_damping)  # w / (w + e), unconstrained
        assert np.max(np.abs(drift - share * null @ null.T @ (target - READY))) < 1e-9
        assert drift @ (target - READY) > 0.0


def test_a_posture_alone_moves_the_arm_and_not_the_tool(panda: Panda) -> None:
    q, prev, target = (
        READY.copy(),
        np.zeros(7),
        READY + np.array([0.4, -0.2, 0.5, 0.3, -0.4, 0.2, 0.3]),
    )
    start, _ = panda.pose(q)
    for _ in range(300):
        jacobian = panda.jacobian(q)
        problem = diffik.Problem(
            jacobian,
            np.zeros(6),
            POSITION_ROWS,
            q,
            prev,
            DT_S,
            panda.limits,
            posture=diffik.Posture(target, 1e-2),
        )
        solution = diffik.solve_qp(problem)
        assert np.max(np.abs(jacobian[:3] @ solution.qdot)) < 1e-12
        q, prev = q + solution.qdot * DT_S, solution.qdot
    projection = np.linalg.svd(panda.jacobian(q)[:3])[2][3:].T
    assert np.linalg.norm(projection.T @ (target - q)) < 0.5 * np.linalg.norm(
        projection.T @ (target - READY)
    )
    assert np.linalg.norm(panda.pose(q)[0] - start) < 2e-3  # what integrating q += qdot dt drifts


def test_more_rows_than_joints_gives_the_least_squares_answer() -> None:
    jacobian = RRBOT.jacobian(RRBOT_Q)
    twist = np.array([0.1, -0.05, 0.02, 0.3, -0.2, 0.1])  # rrbot cannot roll or pitch the tool
    best, residuals, *_ = np.linalg.lstsq(jacobian, twist, rcond=None)
    problem = diffik.Problem(jacobian, twist, diffik.AXES, RRBOT_Q, best, DT_S, RRBOT_LIMITS)
    solution = diffik.solve_qp(problem)
    assert solution.scale == 1.0
    assert np.max(np.abs(solution.qdot - best)) < 1e-12
    assert np.max(np.abs(solution.residual - (twist - jacobian @ best))) < 1e-12
    assert abs(solution.residual @ solution.residual - residuals[0]) < 1e-12
    assert abs(solution.residual[3] - 0.3) < 1e-12
    assert abs(solution.residual[4] + 0.2) < 1e-12


@pytest.mark.parametrize("elbow_rad", [1e-4, 0.0])
def test_near_a_singularity_it_stays_bounded_and_says_singular(elbow_rad: float) -> None:
    q = np.array([0.3, elbow_rad, 0.5])  # stretched out: no radial motion
    radial = np.array([np.cos(0.3), np.sin(0.3), 0.0]) * 0.2
    lifted = radial + np.array([0.0, 0.0, 0.1])  # and up, which it can do
    for twist in (np.r_[radial, 0.0, 0.0, 0.0], np.r_[lifted, 0.0, 0.0, 0.0]):
        for method in ("qp", "damped"):
            problem = diffik.Problem(
                RRBOT.jacobian(q), twist, POSITION_ROWS, q, np.zeros(3), DT_S, RRBOT_LIMITS
            )
            solution = diffik.SOLVERS[method](problem)
            assert np.all(np.isfinite(solution.qdot))
            assert np.all(np.abs(solution.qdot) <= RRBOT_LIMITS.velocity)
            assert diffik.SINGULAR in solution.active
            assert np.linalg.norm(RRBOT.jacobian(q)[:2] @ solution.qdot) < 1e-3  # no radial rush
    with pytest.raises(Singular):
        diffik.solve_exact(
            diffik.Problem(
                RRBOT.jacobian(np.array([0.3, 0.0, 0.5])),
                np.zeros(6),
                POSITION_ROWS,
                q,
                np.zeros(3),
                DT_S,
                RRBOT_LIMITS,
            )
        )


def test_exact_inversion_solves_square_rows_and_refuses_others() -> None:
    jacobian, twist = RRBOT.jacobian(RRBOT_Q), np.array([0.1, -0.05, 0.02, 0.0, 0.0, 0.0])
    inverse = np.linalg.solve(jacobian[:3], twist[:3])
    problem = diffik.Problem(jacobian, twist, POSITION_ROWS, RRBOT_Q, inverse, DT_S, RRBOT_LIMITS)
    exact = diffik.solve_exact(problem)
    assert np.max(np.abs(exact.qdot - inverse)) < 1e-12
    with pytest.raises(ValueError, match="a row per joint"):
        diffik.solve_exact(
            diffik.Problem(jacobian, twist, diffik.AXES, RRBOT_Q, np.zeros(3), DT_S, RRBOT_LIMITS)
        )


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"axes": ("vx", "yaw")}, "axes"),
        ({"axes": ()}, "axes"),
        ({"q": np.zeros(2)}, "q must have shape"),
        ({"twist": np.r_[np.nan, np.zeros(5)]}, "finite"),
        ({"dt_s": 0.0}, "dt_s"),
    ],
)
def test_bad_inputs_are_refused(change: dict[str, Any], message: str) -> None:
    inputs: dict[str, Any] = {
        "jacobian": RRBOT.jacobian(RRBOT_Q),
        "twist": np.zeros(6),
        "axes": POSITION_ROWS,
        "q": RRBOT_Q,
        "qdot_prev": np.zeros(3),
        "dt_s": DT_S,
        "limits": RRBOT_LIMITS,
    }
    with pytest.raises(ValueError, match=message):
        diffik.Problem(**{**inputs, **change})


def check_solution(problem: diffik.Problem, solution: diffik.Solution, method: str = "qp") -> None:
    """Every limit holds (the acceleration limit may give way only to a named position or
    velocity limit); where the direction held, J_c qdot = s v_r: v_c itself for the QP away from
    singularities, the damped-least-squares twist for "damped"."""
    limits, q, qdot, dt_s = problem.limits, problem.q, solution.qdot, problem.dt_s
    assert np.all(np.abs(qdot) <= limits.velocity + 1e-9)
    ceiling = np.maximum(limits.upper - limits.position_margin, q)  # within the margin: no further
    floor = np.minimum(limits.lower + limits.position_margin, q)
    assert np.all(q + qdot * dt_s <= ceiling + 1e-9 * dt_s)  # 1e-9 rad/s over the period
    assert np.all(q + qdot * dt_s >= floor - 1e-9 * dt_s)
    for j in np.flatnonzero(np.abs(qdot - problem.qdot_prev) > limits.acceleration * dt_s + 1e-9):
        name = limits.names[j]
        assert f"acceleration_limit:{name}" in solution.active
        assert {f"position_limit:{name}", f"velocity_limit:{name}"} & set(solution.active)
    assert 0.0 <= solution.scale <= 1.0
    if diffik.OFF_DIRECTION in solution.active:
        return
    rows = rows_of(solution.axes)
    jc, commanded = problem.jacobian[rows], problem.twist[rows]
    if method == "damped":  # J (J^T J + l^2)^-1 J^T v, written out independently
        gram = jc @ jc.T
        commanded = gram @ np.linalg.solve(gram + problem.damping**2 * np.eye(len(rows)), commanded)
    elif diffik.SINGULAR in solution.active:
        return
    elif len(rows) > len(q):  # least squares: the part of v_c in J's range
        commanded = jc @ np.linalg.lstsq(jc, commanded, rcond=None)[0]
    size = 1e-9 * (1.0 + np.linalg.norm(commanded))
    assert np.linalg.norm(jc @ qdot - solution.scale * commanded) < size
    scaled = solution.scale < 1.0 - 1e-9 and bool(np.any(commanded))
    assert (diffik.SCALED in solution.active) == scaled


def random_problem(
    draw: Callable[[st.SearchStrategy[Any]], Any],
    jacobian: Any,
    limits: JointLimits,
    span: tuple[Array, Array],
) -> diffik.Problem:
    count, unit = len(limits.names), st.floats(0.0, 1.0)
    q = span[0] + np.array(draw(st.lists(unit, min_size=count, max_size=count))) * (
        span[1] - span[0]
    )
    twist = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6)))
    twist *= draw(st.sampled_from([0.01, 0.3, 3.0]))
    axes = tuple(draw(st.sets(st.sampled_from(diffik.AXES), min_size=1)))
    j = jacobian(q)
    if draw(st.booleans()):  # moving the way it is asked (the feasible, direction-held cases)
        along = steady(j, twist, tuple(a for a in diffik.AXES if a in axes))
        prev = draw(unit) * along / max(1.0, float(np.max(np.abs(along) / limits.velocity)))
    else:  # any velocity within the limits
        fractions = draw(st.lists(st.floats(-1.0, 1.0), min_size=count, max_size=count))
        prev = np.array(fractions) * limits.velocity
    dt_s = draw(st.sampled_from([0.001, 0.004, 0.01, 0.02]))
    return diffik.Problem(j, twist, axes, q, prev, dt_s, limits)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_limits_always_hold_and_the_direction_holds_where_it_can_panda(
    panda: Panda, data: st.DataObject
) -> None:
    span = (panda.limits.lower, panda.limits.upper)
    problem = random_problem(data.draw, panda.jacobian, panda.limits, span)
    for method in ("qp", "damped"):
        check_solution(problem, diffik.SOLVERS[method](problem), method)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_limits_always_hold_and_the_direction_holds_where_it_can_rrbot(data: st.DataObject) -> None:
    span = (np.array([-np.pi, -np.pi, 0.0]), np.array([np.pi, np.pi, 2.1]))
    problem = random_problem(data.draw, RRBOT.jacobian, RRBOT_LIMITS, span)
    for method in ("qp", "damped"):
        check_solution(problem, diffik.SOLVERS[method](problem), method)


def drive(panda: Panda, twist: Array, periods: int) -> list[tuple[Array, diffik.Solution]]:
    """Command `twist` (all six rows) for `periods` from READY, integrating q += qdot dt."""
    q, prev, trace = READY.copy(), np.zeros(7), []
    for _ in range(periods):
        problem = diffik.Problem(panda.jacobian(q), twist, diffik.AXES, q, prev, DT_S, panda.limits)
        solution = diffik.solve_qp(problem)
        check_solution(problem, solution)
        trace.append((q, solution))
        q, prev = q + solution.qdot * DT_S, solution.qdot
    return [*trace, (q, trace[-1][1])]


def test_driven_into_a_joint_limit_the_tool_slows_along_its_line_and_stops(panda: Panda) -> None:
    twist = np.array([-0.3, 0.0, 0.0, 0.0, 0.0, 0.0])  # back toward the base, orientation held
    trace = drive(panda, twist, 400)
    start, rotation = panda.pose(READY)
    positions = np.array([panda.pose(q)[0] for q, _ in trace])
    steps = np.diff(positions, axis=0)
    qs = np.array([q for q, _ in trace])
    assert np.all(qs <= panda.limits.upper + 1e-3)
    assert np.all(qs >= panda.limits.lower - 1e-3)
    assert not any(diffik.OFF_DIRECTION in s.active for _, s in trace)
    assert np.all(steps[:, 0] <= 1e-9)  # never back along the line
    sideways = np.linalg.norm(steps[:, 1:], axis=1)
    assert np.all(sideways <= 0.02 * np.abs(steps[:, 0]) + 1e-9)  # what q += qdot dt bends
    assert np.linalg.norm(positions[-1, 1:] - start[1:]) < 5e-3  # 2.1 mm over 0.43 m, first order
    assert np.linalg.norm(panda.pose(trace[-1][0])[1] - rotation) < 1e-2
    scales = np.array([s.scale for _, s in trace])
    assert scales[50] == 1.0
    assert scales[-1] < 1e-3  # at rest against the limit
    assert "position_limit:panda_joint2" in trace[-1][1].active


def test_driven_out_of_reach_the_arm_comes_to_rest_at_the_singularity(panda: Panda) -> None:
    twist = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])  # away from the base, orientation held
    trace = drive(panda, twist, 400)
    rows = [panda.jacobian(q) @ s.qdot for q, s in trace[:-1]]
    sideways = max(float(np.linalg.norm(r[1:])) for r in rows)
    off = sum(diffik.OFF_DIRECTION in s.active for _, s in trace)
    assert trace[-1][1].min_singular_value < 1e-3
    assert diffik.SINGULAR in trace[-1][1].active
    assert np.max(np.abs(trace[-1][1].qdot)) < 1e-3  # at rest, not thrashing
    assert off <= 20  # periods in which the acceleration limits bent the direction
    assert sideways < 0.01  # m/s or rad/s, against 0.3 m/s commanded
