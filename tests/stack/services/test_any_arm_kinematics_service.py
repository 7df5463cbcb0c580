"""`velkin kinematics --robot panda` and `--robot iiwa` as real subprocesses on loopback: replies
held against velkin.robot.chain_kinematics and Pinocchio at a few configurations; twists round
trip; axes; limits; numerical inverse position; batches; errors; the URDF check at start.

The service answers one configuration with Pinocchio (velkin.robot.rigid_body) and a batch with
velkin's numpy chain (velkin.robot.chain_kinematics), so each reply is held to the other engine:
a batch's to Pinocchio, one configuration's to velkin's numpy (`one_jacobian`)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import zenoh
from numpy.typing import NDArray
from pinocchio_reference import configurations, pinocchio_reference, rotation_from_quaternion
from stacks import ask, stop_first

from velkin.robot.catalog import load_model
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.model import RobotModel
from velkin.schemas.base import alive_key, encode
from velkin.schemas.sim import ROBOT, RobotReply
from velkin.sim.config import SimConfig
from velkin.sim.robot_info import robot_reply as simulator_robot_reply
from velkin.stack.launch import Stack, free_loopback_port
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import session_id, wait_for_services

Array = NDArray[np.float64]
ROBOTS = ("panda", "iiwa")
EXACT = 1e-9  # against Pinocchio (measured about 1e-15)
SIX = ["vx", "vy", "vz", "wx", "wy", "wz"]


def namespace_of(robot: str) -> str:
    return f"anyarm_{robot}"


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Iterator[zenoh.Session]:
    """A router and one `velkin kinematics --robot R` per robot, each under a namespace of its
    own; a client session connected to them."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace="anyarm", connect=(endpoint,))
    with Stack(options, log_dir=tmp_path_factory.mktemp("anyarm")) as stack:
        stack.start_router(endpoint)
        for robot in ROBOTS:
            flags = replace(options, namespace=namespace_of(robot)).to_flags()
            name = f"kinematics-{robot}"
            stack.start(name, "kinematics", "--robot", robot, *flags, zenoh_flags=False)
        with open_session(options) as client:
            for robot in ROBOTS:
                wait_for_services(client, namespace_of(robot), ["kinematics"], timeout_s=60)
            yield client


def answer(session: zenoh.Session, robot: str, query: str, body: dict[str, Any]) -> dict[str, Any]:
    """The reply of kinematics/QUERY, which must not be an error."""
    ok, reply = ask(session, namespace_of(robot), f"kinematics/{query}", body, timeout_s=20)
    assert ok, reply
    return reply


def refusal(session: zenoh.Session, robot: str, query: str, body: dict[str, Any]) -> str:
    """The error of kinematics/QUERY, which must be one."""
    ok, reply = ask(session, namespace_of(robot), f"kinematics/{query}", body, timeout_s=20)
    assert not ok, reply
    return str(reply["error"])


def one_jacobian(model: RobotModel, q: Array) -> Array:
    """The Jacobian at one configuration, from velkin's numpy chain: the judge of the service's
    one-configuration replies, which Pinocchio computes."""
    jacobian: Array = ChainKinematics(model).jacobian(q)
    return jacobian


def samples(model: RobotModel, count: int = 4, seed: int = 7) -> Array:
    """Configurations a little inside the limits and away from singularities (the smallest
    singular value of the Jacobian at least 0.1, twice where the service starts damping)."""
    candidates = configurations(model, count=20 * count, seed=seed) * 0.9
    sigma = np.linalg.svd(ChainKinematics(model).jacobian(candidates), compute_uv=False)
    return candidates[sigma[:, -1] >= 0.1][:count]


@pytest.mark.parametrize("robot", ROBOTS)
def test_forward_position_matches_the_chain_and_pinocchio(
    session: zenoh.Session, robot: str
) -> None:
    model = load_model(robot)
    q = samples(model)
    reply = answer(session, robot, "forward_position", {"q": q.tolist()})
    reference = pinocchio_reference(model, q)
    position, pose = np.array(reply["position"]), np.array(reply["world_from_tool"])
    assert np.abs(position - reference.poses[:, :3, 3]).max() <= EXACT
    assert np.abs(pose - reference.poses).max() <= EXACT
    assert np.abs(pose - ChainKinematics(model).tool_pose(q)).max() <= 1e-12
    quaternion = np.array(reply["orientation"])
    assert quaternion.shape == (len(q), 4)
    assert np.all(quaternion[:, 3] >= 0.0)
    assert np.abs(rotation_from_quaternion(quaternion) - reference.poses[:, :3, :3]).max() <= EXACT
    for ours, rotation in zip(quaternion, reference.poses[:, :3, :3], strict=True):
        theirs = pin.Quaternion(rotation).coeffs()  # x, y, z, w
        assert min(np.abs(ours - theirs).max(), np.abs(ours + theirs).max()) <= EXACT
    one = answer(session, robot, "forward_position", {"q": q[0].tolist()})  # Pinocchio's
    assert one["orientation"] == pytest.approx(quaternion[0].tolist(), abs=1e-12)
    assert np.abs(np.array(one["world_from_tool"]) - pose[0]).max() <= 1e-12


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_jacobian_is_6_by_7_with_the_conditioning_of_the_controlled_rows(
    session: zenoh.Session, robot: str
) -> None:
    model = load_model(robot)
    q = samples(model, seed=11)
    for row in q:
        jacobian = one_jacobian(model, row)
        reply = answer(session, robot, "jacobian", {"q": row.tolist()})
        assert np.array(reply["jacobian"]).shape == (6, 7)
        assert np.abs(np.array(reply["jacobian"]) - jacobian).max() <= EXACT
        sigma = np.linalg.svd(jacobian, compute_uv=False)
        assert reply["axes"] == SIX
        assert reply["singular_values"] == pytest.approx(sigma.tolist(), rel=1e-9)
        assert reply["manipulability"] == pytest.approx(
            np.sqrt(np.linalg.det(jacobian @ jacobian.T))
        )
        assert reply["condition_number"] == pytest.approx(sigma[0] / sigma[-1], rel=1e-9)
        linear = answer(session, robot, "jacobian", {"q": row.tolist(), "axes": ["vz", "vx", "vy"]})
        block = jacobian[:3]
        assert linear["axes"] == ["vx", "vy", "vz"]
        assert len(linear["singular_values"]) == 3
        assert linear["manipulability"] == pytest.approx(np.sqrt(np.linalg.det(block @ block.T)))


@pytest.mark.parametrize("robot", ROBOTS)
def test_forward_velocity_is_the_jacobian_times_qdot(session: zenoh.Session, robot: str) -> None:
    model = load_model(robot)
    q = samples(model, count=3, seed=3)
    qdot = np.random.default_rng(1).uniform(-0.5, 0.5, size=q.shape)
    reply = answer(session, robot, "forward_velocity", {"q": q.tolist(), "qdot": qdot.tolist()})
    expected = np.einsum("mij,mj->mi", pinocchio_reference(model, q).jacobians, qdot)
    assert np.abs(np.array(reply["twist"]) - expected).max() <= EXACT


@pytest.mark.parametrize("method", ["damped", "qp", "exact"])
@pytest.mark.parametrize("robot", ROBOTS)
def test_a_twist_round_trips_through_inverse_velocity(
    session: zenoh.Session, robot: str, method: str
) -> None:
    model = load_model(robot)
    for q in samples(model, count=3, seed=5):
        qdot = np.random.default_rng(2).uniform(-0.2, 0.2, size=q.shape)  # within every limit
        twist = answer(session, robot, "forward_velocity", {"q": q.tolist(), "qdot": qdot.tolist()})
        body = {"q": q.tolist(), "twist": twist["twist"], "method": method}
        inverse = answer(session, robot, "inverse_velocity", body)
        assert (inverse["method"], inverse["axes"], inverse["scale"]) == (method, SIX, 1.0)
        assert np.abs(inverse["residual"]).max() <= EXACT
        back = answer(
            session, robot, "forward_velocity", {"q": q.tolist(), "qdot": inverse["qdot"]}
        )
        assert np.abs(np.array(back["twist"]) - twist["twist"]).max() <= EXACT
        jacobian = one_jacobian(model, q)
        assert np.abs(jacobian @ np.array(inverse["qdot"]) - twist["twist"]).max() <= EXACT


@pytest.mark.parametrize("method", ["damped", "qp", "exact"])
def test_linear_axes_follow_the_velocity_and_leave_the_orientation_free(
    session: zenoh.Session, method: str
) -> None:
    model = load_model("panda")
    q = samples(model, count=1, seed=9)[0]
    velocity = [0.05, -0.02, 0.03]
    jacobian = one_jacobian(model, q)
    for body in (
        {"velocity": velocity},
        {"twist": [*velocity, 0.5, -0.5, 0.5], "axes": ["vx", "vy", "vz"]},  # angular: ignored
    ):
        reply = answer(
            session, "panda", "inverse_velocity", {"q": q.tolist(), "method": method, **body}
        )
        assert reply["axes"] == ["vx", "vy", "vz"]
        assert reply["scale"] == 1.0
        assert np.abs(reply["residual"]).max() <= EXACT
        moved = jacobian @ np.array(reply["qdot"])
        assert moved[:3] == pytest.approx(velocity, abs=EXACT)
        assert np.abs(moved[3:]).max() > 1e-3  # the orientation is free, and it turns
    held = {"q": q.tolist(), "velocity": velocity, "axes": SIX, "method": method}  # turn held at 0
    reply = answer(session, "panda", "inverse_velocity", held)
    assert (jacobian @ np.array(reply["qdot"])) == pytest.approx([*velocity, 0, 0, 0], abs=EXACT)


def test_qp_keeps_the_velocity_limits_and_scales_the_twist_along_itself(
    session: zenoh.Session,
) -> None:
    model = load_model("panda")
    q = samples(model, count=1, seed=9)[0]
    twist = [3.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # far beyond what the joints can give
    reply = answer(
        session, "panda", "inverse_velocity", {"q": q.tolist(), "twist": twist, "method": "qp"}
    )
    qdot, scale = np.array(reply["qdot"]), reply["scale"]
    assert 0.0 < scale < 1.0
    assert "scaling" in reply["active"]
    assert any(a.startswith("velocity_limit:panda_joint") for a in reply["active"])
    assert np.all(np.abs(qdot) <= np.array(model.velocity_limits) + 1e-9)
    jacobian = one_jacobian(model, q)
    assert jacobian @ qdot == pytest.approx(scale * np.array(twist), abs=1e-9)  # direction held
    assert np.abs(reply["residual"]).max() <= 1e-9


def test_qp_keeps_acceleration_limits_from_qdot_prev(session: zenoh.Session) -> None:
    model = load_model("panda")
    q = samples(model, count=1, seed=9)[0]
    body = {
        "q": q.tolist(),
        "twist": [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
        "method": "qp",
        "dt_s": 0.01,
        "acceleration_limit": [5.0] * 7,
        "qdot_prev": [0.0] * 7,
    }
    reply = answer(session, "panda", "inverse_velocity", body)
    assert np.abs(reply["qdot"]).max() <= 5.0 * 0.01 + 1e-9
    assert reply["scale"] < 1.0
    assert any(a.startswith("acceleration_limit:") for a in reply["active"])


PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
WRONG_LENGTHS = [
    ("jacobian", {"q": [0.1, 0.2, 0.3]}, "got 3"),
    ("forward_position", {"q": [[0.0] * 7, [0.0] * 6]}, "`q[1]` has 6"),
    ("forward_velocity", {"q": [0.0] * 7, "qdot": [0.0] * 3}, "`qdot` must be 7 numbers"),
    (
        "inverse_velocity",
        {"q": [0.1] * 7, "twist": [0.0] * 6, "method": "qp", "qdot_prev": [0.0] * 2},
        "`qdot_prev` must be 7 numbers",
    ),
    (
        "inverse_velocity",
        {"q": [0.1] * 7, "twist": [0.0] * 6, "method": "qp", "acceleration_limit": [1.0] * 3},
        "`acceleration_limit` must be 7 numbers",
    ),
]


@pytest.mark.parametrize(
    ("query", "body", "complaint"), WRONG_LENGTHS, ids=[c for *_, c in WRONG_LENGTHS]
)
def test_a_vector_of_the_wrong_length_names_the_length_and_the_joints(
    session: zenoh.Session, query: str, body: dict[str, Any], complaint: str
) -> None:
    error = refusal(session, "panda", query, body)
    assert complaint in error
    assert "7 numbers, one per joint" in error
    assert all(name in error for name in PANDA_JOINTS), error
    assert answer(session, "panda", "jacobian", {"q": [0.1] * 7})["axes"] == SIX


OTHER_BAD_REQUESTS = [
    ("inverse_velocity", {"q": [0.1] * 7, "twist": [0.0] * 5}, "`twist` must be 6 numbers"),
    ("inverse_velocity", {"q": [0.1] * 7, "velocity": [0] * 3, "twist": [0] * 6}, "exactly one"),
    ("inverse_velocity", {"q": [0.1] * 7}, "exactly one"),
    ("inverse_velocity", {"q": [0.0] * 7, "twist": [0.1] + [0] * 5, "method": "exact"}, "singular"),
    (
        "inverse_velocity",
        {"q": [0.1] * 7, "velocity": [0] * 3, "axes": ["vq"]},
        "`axes[0]` cannot be 'vq'",
    ),
    (
        "inverse_velocity",
        {"q": [0.1] * 7, "velocity": [0] * 3, "axes": []},
        "`axes` must have at least 1 entry",
    ),
    ("inverse_velocity", {"q": [[0.1] * 7] * 2, "velocity": [[0] * 3] * 3}, "3 rows, q has 2"),
    (
        "inverse_position",
        {"position": [0.4, 0, 0.5], "orientation": [0, 0, 0, 0]},
        "unit quaternion",
    ),
    (
        "inverse_position",
        {"position": [0.4, 0, 0.5], "orientation": [0, 0, 1]},
        "`orientation` must",
    ),
    ("inverse_position", {"position": [[0.4, 0.0, 0.5]] * 33}, "at most 32"),
]


@pytest.mark.parametrize(
    ("query", "body", "complaint"), OTHER_BAD_REQUESTS, ids=[c for *_, c in OTHER_BAD_REQUESTS]
)
def test_bad_requests_get_an_error_saying_why(
    session: zenoh.Session, query: str, body: dict[str, Any], complaint: str
) -> None:
    assert complaint in refusal(session, "panda", query, body)


def target_of(model: RobotModel, q: Array) -> tuple[list[float], list[float]]:
    """The tool position and orientation (x, y, z, w) at q."""
    pose = pinocchio_reference(model, q[None]).poses[0]
    return pose[:3, 3].tolist(), pin.Quaternion(pose[:3, :3]).coeffs().tolist()


@pytest.mark.parametrize("with_orientation", [False, True], ids=["position", "pose"])
@pytest.mark.parametrize("robot", ROBOTS)
def test_inverse_position_answers_solutions_that_reach_the_target(
    session: zenoh.Session, robot: str, with_orientation: bool
) -> None:
    model = load_model(robot)
    position, orientation = target_of(model, samples(model, count=1, seed=21)[0])
    body: dict[str, Any] = {"position": position}
    if with_orientation:
        body["orientation"] = orientation
    solutions = np.array(answer(session, robot, "inverse_position", body)["solutions"])
    assert solutions.ndim == 2
    assert solutions.shape[1] == 7
    if not with_orientation:
        assert len(solutions) >= 2  # a redundant arm: more than one way to put the tool there
    assert np.all(solutions >= np.array(model.position_lower))
    assert np.all(solutions <= np.array(model.position_upper))
    poses = pinocchio_reference(model, solutions).poses
    assert np.abs(poses[:, :3, 3] - position).max() < 1e-6
    if with_orientation:
        wanted = rotation_from_quaternion(np.array([orientation]))[0]
        assert np.abs(poses[:, :3, :3] - wanted).max() < 1e-6


def test_an_unreachable_target_is_refused_with_the_reason(session: zenoh.Session) -> None:
    error = refusal(session, "panda", "inverse_position", {"position": [2.0, 0.0, 0.5]})
    assert "out of reach" in error
    assert "closest" in error
    pose = {"position": [2.0, 0.0, 0.5], "orientation": [0.0, 0.0, 0.0, 1.0]}
    assert "with orientation [0, 0, 0, 1]" in refusal(session, "panda", "inverse_position", pose)
    batch = {"position": [[0.4, 0.1, 0.5], [2.0, 0.0, 0.5]]}
    assert refusal(session, "panda", "inverse_position", batch).startswith("position[1]: ")


def test_batches_answer_what_each_configuration_answers_alone(session: zenoh.Session) -> None:
    model = load_model("panda")
    q = samples(model, count=3, seed=31)
    twist = [0.05, 0.0, -0.03, 0.0, 0.1, 0.0]
    for method in ("damped", "qp"):
        batch = answer(
            session,
            "panda",
            "inverse_velocity",
            {"q": q.tolist(), "twist": twist, "method": method},
        )
        assert len(batch["qdot"]) == len(batch["scale"]) == len(batch["active"]) == 3
        for index, row in enumerate(q):
            one = answer(
                session,
                "panda",
                "inverse_velocity",
                {"q": row.tolist(), "twist": twist, "method": method},
            )
            assert batch["qdot"][index] == pytest.approx(one["qdot"], abs=1e-12)
            assert batch["residual"][index] == pytest.approx(one["residual"], abs=1e-12)
            assert batch["condition_number"][index] == pytest.approx(one["condition_number"])
    jacobians = answer(session, "panda", "jacobian", {"q": q.tolist()})
    assert np.array(jacobians["jacobian"]).shape == (3, 6, 7)
    assert len(jacobians["manipulability"]) == 3
    targets = [target_of(model, row)[0] for row in q[:2]]
    solved = answer(session, "panda", "inverse_position", {"position": targets})["solutions"]
    assert len(solved) == 2
    for target, solutions in zip(targets, solved, strict=True):
        reached = ChainKinematics(model).forward_position(np.array(solutions))[0]
        assert np.abs(reached - target).max() < 1e-6


def robot_reply(model: RobotModel) -> RobotReply:
    """What a simulator of `model` answers on sim/robot (the simulator's own function)."""
    return simulator_robot_reply(model, SimConfig(clock="lockstep"))


def test_it_refuses_to_start_beside_a_simulator_of_another_robot(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace="otherarm", connect=(endpoint,))
    description = encode(robot_reply(load_model("iiwa")))

    def describe(query: zenoh.Query) -> None:
        with query:
            query.reply(query.key_expr, description)

    with Stack(options, log_dir=tmp_path) as stack, open_session(options) as simulator:
        stack.start_router(endpoint)
        _queryable = simulator.declare_queryable(ROBOT.key_in("otherarm"), describe)
        _token = simulator.liveliness().declare_token(
            alive_key("otherarm", "sim", session_id(simulator))
        )
        same = stack.start("same", "kinematics", "--robot", "iiwa")
        wait_for_services(simulator, "otherarm", ["kinematics"], timeout_s=60)
        assert same.running()
        stop_first(stack, ["same"])  # the next one must not find a kinematics service running
        other = stack.start("other", "kinematics", "--robot", "panda")
        assert other.process.wait(timeout=60) == 2
        log = (tmp_path / "other.log").read_text()
        assert "SHA-256" in log
        assert "start both with the same --robot" in log


def test_json_replies_are_plain_lists(session: zenoh.Session) -> None:
    """Every reply field is JSON any client reads: no NaN, numbers and lists only."""
    reply = answer(session, "iiwa", "inverse_velocity", {"q": [0.0] * 7, "twist": [0.1] + [0] * 5})
    text = json.dumps(reply, allow_nan=False)
    assert "singularity" in text  # iiwa at 0 is singular: the damping says so
    assert reply["damped"] is True
    assert reply["condition_number"] is None
