"""The kinematics service over real Zenoh sessions on loopback: answers, errors, traces."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import msgspec
import numpy as np
import pytest
import zenoh
from stacks import ask, loopback_config

from velkin.kinematics.config import KinematicsConfig
from velkin.kinematics.service import serve
from velkin.robot.chain_kinematics import quaternion_from_matrix
from velkin.robot.diffik import AXES
from velkin.robot.kinematics import default_kinematics
from velkin.schemas.base import alive_key, decode, encode
from velkin.schemas.sim import JOINT_STATES, LATEST_STATE, JointState
from velkin.schemas.trace import ServiceCall
from velkin.stack.launch import free_loopback_port
from velkin.transport.streams import session_id, wait_for_services

Sessions = tuple[zenoh.Session, zenoh.Session]


def served(server: zenoh.Session, client: zenoh.Session, namespace: str) -> zenoh.Session:
    """The kinematics service on `server`, ready; `client` is returned for the test."""
    serve(server, namespace, KinematicsConfig()).ready()
    wait_for_services(client, namespace, ["kinematics"], timeout_s=10)
    return client


@pytest.fixture(scope="module")
def namespace() -> str:
    """The namespace of the service that this module's read-only tests share."""
    return "test_kinematics_service"


@pytest.fixture(scope="module")
def kinematics(namespace: str) -> Iterator[zenoh.Session]:
    """One kinematics service for the tests that only ask it (a service takes 0.5 s to make
    sure it is the only one); the client's session is returned."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    with (
        zenoh.open(loopback_config(listen=[endpoint])) as server,
        zenoh.open(loopback_config(connect=[endpoint])) as client,
    ):
        yield served(server, client, namespace)


@pytest.fixture
def own_namespace(request: pytest.FixtureRequest) -> str:
    return "own_" + "".join(c if c.isalnum() else "_" for c in request.node.name)[:40]


@pytest.fixture
def own_kinematics(session_pair: Sessions, own_namespace: str) -> tuple[zenoh.Session, str]:
    """A service of the test's own, for a test that changes what it follows: the client's
    session and the service's namespace."""
    return served(*session_pair, own_namespace), own_namespace


def test_each_query_answers_with_the_documented_fields(
    kinematics: zenoh.Session, namespace: str
) -> None:
    ok, forward = ask(
        kinematics, namespace, "kinematics/forward_position", {"q": [0.0, 1.5707963267948966, 1.0]}
    )
    assert ok
    assert forward["position"] == pytest.approx([0.9, 1.0, 1.0])
    assert len(forward["world_from_tool"]) == 4
    ok, inverse = ask(
        kinematics, namespace, "kinematics/inverse_position", {"position": [0.9, 1.0, 1.0]}
    )
    assert ok
    assert len(inverse["solutions"]) == 2
    ok, jacobian = ask(kinematics, namespace, "kinematics/jacobian", {"q": [0.3, 1.2, 1.0]})
    assert ok
    assert len(jacobian["jacobian"]) == 6
    assert jacobian["manipulability"] == pytest.approx(0.9 * 0.932039, rel=1e-5)
    assert jacobian["condition_number"] > 1
    ok, twist = ask(
        kinematics,
        namespace,
        "kinematics/forward_velocity",
        {"q": [0.0, 1.57, 1.0], "qdot": [0.1, 0.0, 0.2]},
    )
    assert ok
    assert len(twist["twist"]) == 6
    assert twist["twist"][2] == pytest.approx(0.2)
    ok, rates = ask(
        kinematics,
        namespace,
        "kinematics/inverse_velocity",
        {"q": [0.3, 1.2, 1.0], "velocity": [0.0, 0.2, 0.0]},
    )
    assert ok
    assert rates["damped"] is False
    assert rates["method"] == "damped"


def test_a_batch_gets_a_leading_n(kinematics: zenoh.Session, namespace: str) -> None:
    ok, reply = ask(
        kinematics, namespace, "kinematics/jacobian", {"q": [[0.3, 1.2, 1.0], [0.0, 0.0, 0.0]]}
    )
    assert ok
    assert len(reply["jacobian"]) == 2
    assert reply["condition_number"][1] is None  # singular: infinite
    ok, reply = ask(
        kinematics,
        namespace,
        "kinematics/inverse_position",
        {"position": [[0.9, 1.0, 1.0], [1.9, 0.0, 0.5]]},
    )
    assert ok
    assert [len(s) for s in reply["solutions"]] == [2, 1]


def test_one_configuration_answers_as_the_same_one_in_a_batch(
    kinematics: zenoh.Session, namespace: str
) -> None:
    """rrbot's inverse velocity for one q (the PID's query every period, on Python floats) gives
    every field of the batch path's answer for it, to the bit, singular configurations too."""
    rng = np.random.default_rng(7)
    q2s = [*rng.uniform(-3.0, 3.0, 6), 0.0, 1e-12, np.pi]  # the last three singular
    for q2 in q2s:
        q = [float(rng.uniform(-3.0, 3.0)), float(q2), float(rng.uniform(0.0, 1.0))]
        velocity = rng.uniform(-0.5, 0.5, 3).tolist()
        for method in ("damped", "exact"):
            request = {"q": q, "velocity": velocity, "method": method}
            one_ok, one = ask(kinematics, namespace, "kinematics/inverse_velocity", request)
            batch_request = {"q": [q, q], "velocity": [velocity, velocity], "method": method}
            key = "kinematics/inverse_velocity"
            batch_ok, batch = ask(kinematics, namespace, key, batch_request)
            assert one_ok == batch_ok, (q, method, one, batch)
            if not one_ok:
                assert method == "exact"
                assert "singular" in one["error"]
                continue
            assert one == {k: v if k in ("method", "axes") else v[0] for k, v in batch.items()}


RRBOT_JOINTS = ["joint1", "joint2", "joint3"]


def at_rest(seq: int, position: list[float], names: list[str] | None = None) -> JointState:
    """Joint state `seq` (of 1 ms periods) of an arm (rrbot's joints) at rest at `position`."""
    return JointState(
        seq=seq,
        stamp_ns=0,
        sim_time_s=seq * 0.001,
        name=RRBOT_JOINTS if names is None else names,
        position=position,
        velocity=[0, 0, 0],
        effort=[0, 0, 0],
    )


def as_simulator(session: zenoh.Session, namespace: str) -> tuple[zenoh.LivelinessToken, bytes]:
    """Make `session` the live simulator: its token, and the session id its samples carry."""
    source = session_id(session)
    return session.liveliness().declare_token(alive_key(namespace, "sim", source)), source.encode()


def test_without_q_it_uses_the_latest_joint_state(
    own_kinematics: tuple[zenoh.Session, str],
) -> None:
    kinematics, namespace = own_kinematics
    ok, reply = ask(kinematics, namespace, "kinematics/forward_position", {})
    assert not ok
    assert "no joint state yet" in str(reply["error"])
    _token, source = as_simulator(kinematics, namespace)
    stranger = at_rest(8, [0.0, 0.0, 2.0])
    state = at_rest(7, [0.0, 0.0, 0.5])
    for _ in range(100):  # the service follows the joint states from its first q-less call on
        kinematics.put(JOINT_STATES.key_in(namespace), encode(stranger))  # not the simulator's
        kinematics.put(JOINT_STATES.key_in(namespace), encode(state), attachment=source)
        ok, reply = ask(kinematics, namespace, "kinematics/forward_position", {})
        if ok:
            break
    assert ok
    assert reply["position"] == pytest.approx([1.9, 0.0, 0.5])
    assert reply["q"] == [0.0, 0.0, 0.5]


def test_without_q_it_asks_the_simulator_for_its_latest_state(
    session_pair: Sessions, own_namespace: str
) -> None:
    namespace = own_namespace
    server, client = session_pair
    state = at_rest(3, [0.0, 0.0, 1.5])

    def latest(query: zenoh.Query) -> None:
        with query:
            query.reply(query.key_expr, encode(state))

    client.declare_queryable(LATEST_STATE.key_in(namespace), latest)
    _token, _ = as_simulator(client, namespace)
    serve(server, namespace, KinematicsConfig()).ready()
    wait_for_services(client, namespace, ["kinematics"], timeout_s=10)
    ok, reply = ask(client, namespace, "kinematics/forward_position", {})
    assert ok
    assert reply["q"] == [0.0, 0.0, 1.5]


BAD_REQUESTS = [
    ("jacobian", b"not json", "not valid JSON"),
    ("jacobian", b"[1, 2, 3]", "the request must be an object, not an array"),
    ("jacobian", b'{"q": [1, 2]}', "`q` must be"),
    ("jacobian", b'{"q": "0,1,2"}', "`q` must be an array or null, not a string"),
    ("jacobian", b'{"q": [NaN, 1, 2]}', "not valid JSON"),
    ("jacobian", b'{"q": [1e999, 1, 2]}', "out of range"),
    ("jacobian", b'{"q": [Infinity, 1, 2]}', "not valid JSON"),
    (
        "jacobian",
        b'{"qq": [0, 1, 2]}',
        "unknown field `qq`: did you mean `q`? This request takes: q,",
    ),
    (
        "forward_velocity",
        b'{"q": [0, 1, 2]}',
        "missing required field `qdot` (this request takes: q, qdot",
    ),
    (
        "forward_velocity",
        b'{"q": [[0, 1, 2], [0, 1, 2]], "qdot": [[0, 0, 0]] }',
        "qdot has 1 rows, q has 2",
    ),
    (
        "inverse_velocity",
        b'{"q": [0, 0, 1], "velocity": [0, 0.2, 0], "method": "exact"}',
        "singular",
    ),
    (
        "inverse_velocity",
        b'{"q": [0, 1, 1], "velocity": [0, 0.2, 0], "method": "magic"}',
        "`method` cannot be 'magic': it must be one of damped, exact, qp",
    ),
    ("jacobian", b'{"q": [1, 2, 3, 4]}', "one per joint (joint1, joint2, joint3)"),
    (
        "jacobian",
        b'{"q": [0, 1, 2], "axes": ["vz", "vv"]}',
        "`axes[1]` cannot be 'vv': it must be one of vx, vy, vz, wx, wy, wz",
    ),
    (
        "inverse_velocity",
        b'{"q": [0, 1, 1], "velocity": [0, 0.2, 0], "twist": [0, 0, 0, 0, 0, 0]}',
        "exactly one of `velocity`",
    ),
    (
        "inverse_velocity",
        b'{"q": [0, 1, 1], "twist": [0, 0.2, 0, 0, 0, 0], "axes": ["vx", "vy", "vz", "wz"], '
        b'"method": "exact"}',
        "at most a controlled row per joint",
    ),
    (
        "inverse_velocity",
        b'{"q": [0, 1, 1], "velocity": [0, 0.2, 0], "qdot_prev": [0, 0], "method": "qp"}',
        "`qdot_prev` must be 3 numbers",
    ),
    ("inverse_position", b'{"position": [3, 0, 1]}', "unreachable: radius 3 m"),
    ("inverse_position", b'{"position": [[0.9, 1, 1], [3, 0, 1]]}', "position[1]"),
    ("jacobian", b'{"q": [' + b"0," * 600_000 + b"0]}", "over the 1048576 byte limit"),
    ("jacobian", b"\xff\xfe\x00", "not valid JSON"),
]


@pytest.mark.parametrize(
    ("query", "payload", "complaint"), BAD_REQUESTS, ids=[c for _, _, c in BAD_REQUESTS]
)
def test_bad_input_gets_an_error_reply_and_the_service_keeps_serving(
    kinematics: zenoh.Session, namespace: str, query: str, payload: bytes, complaint: str
) -> None:
    ok, reply = ask(kinematics, namespace, f"kinematics/{query}", payload)
    assert not ok
    assert complaint in str(reply["error"]), reply
    ok, after = ask(kinematics, namespace, "kinematics/jacobian", {"q": [0.3, 1.2, 1.0]})
    assert ok
    assert "jacobian" in after


def test_a_service_told_a_damping_that_cannot_damp_says_so_for_one_pose_and_a_batch(
    session_pair: Sessions, own_namespace: str
) -> None:
    """`velkin kinematics --damping-threshold 0`: every damped closed-form query, one
    configuration (the float path) or a batch, is refused in words, and exact ones are answered."""
    server, client = session_pair
    serve(server, own_namespace, KinematicsConfig(damping_threshold=0.0)).ready()
    wait_for_services(client, own_namespace, ["kinematics"], timeout_s=10)
    for q in ([0.3, 1.2, 1.0], [[0.3, 1.2, 1.0], [0.1, 0.5, 0.2]]):
        ok, reply = ask(
            client, own_namespace, "kinematics/inverse_velocity", {"q": q, "velocity": [0, 0.2, 0]}
        )
        assert not ok
        assert "damped inversion needs damping_threshold > 0" in str(reply["error"]), reply
    exact = {"q": [0.3, 1.2, 1.0], "velocity": [0, 0.2, 0], "method": "exact"}
    ok, reply = ask(client, own_namespace, "kinematics/inverse_velocity", exact)
    assert ok, reply
    assert reply["damping"] == 0.0


def test_every_answered_call_is_traced(kinematics: zenoh.Session, namespace: str) -> None:
    calls: list[ServiceCall] = []
    got_error = threading.Event()

    def on_trace(sample: zenoh.Sample) -> None:
        call = decode(sample.payload.to_bytes(), ServiceCall)
        calls.append(call)
        if call.query == "inverse_position":
            got_error.set()

    kinematics.declare_subscriber(f"{namespace}/trace/kinematics/**", on_trace)
    for _ in range(100):  # the subscription needs a moment to reach the service's session
        ask(kinematics, namespace, "kinematics/jacobian", {"q": [0.3, 1.2, 1.0]})
        if calls:
            break
    ask(kinematics, namespace, "kinematics/inverse_position", {"position": [5, 0, 0]})
    assert got_error.wait(5)
    good = calls[0]
    bad = next(c for c in calls if c.query == "inverse_position")
    assert (good.service, good.query, good.error) == ("kinematics", "jacobian", None)
    assert msgspec.json.decode(good.request) == {"q": [0.3, 1.2, 1.0]}
    assert "jacobian" in msgspec.json.decode(good.reply)
    assert "unreachable" in str(bad.error)
    assert msgspec.json.decode(bad.reply) is None
    assert good.duration_s > 0
    assert [c.seq for c in calls] == sorted(c.seq for c in calls)


def test_rrbot_keeps_every_field_and_gains_the_new_ones(
    kinematics: zenoh.Session, namespace: str
) -> None:
    closed = default_kinematics()
    q = [0.3, 1.2, 1.0]
    ok, forward = ask(kinematics, namespace, "kinematics/forward_position", {"q": q})
    assert ok
    rotation = closed.forward_position(np.array(q))[1][:3, :3]
    assert forward["orientation"] == pytest.approx(quaternion_from_matrix(rotation).tolist())
    ok, jacobian = ask(kinematics, namespace, "kinematics/jacobian", {"q": q})
    assert ok
    assert jacobian["axes"] == ["vx", "vy", "vz"]
    assert jacobian["singular_values"] == pytest.approx(closed.singular_values(q).tolist())
    ok, six = ask(kinematics, namespace, "kinematics/jacobian", {"q": q, "axes": list(AXES)})
    assert ok
    whole = np.linalg.svd(closed.jacobian(q), compute_uv=False)
    assert six["singular_values"] == pytest.approx(whole.tolist())  # min(6, 3) of them
    request = {"q": q, "velocity": [0.0, 0.2, 0.0], "method": "exact"}
    ok, exact = ask(kinematics, namespace, "kinematics/inverse_velocity", request)
    assert ok
    assert exact["qdot"] == pytest.approx(
        closed.inverse_velocity(q, [0, 0.2, 0], method="exact").qdot.tolist()
    )
    assert (exact["axes"], exact["scale"], exact["active"]) == (["vx", "vy", "vz"], 1.0, [])
    assert np.abs(exact["residual"]).max() <= 1e-12
    near = {"q": [0.3, 0.01, 1.0], "velocity": [0.0, 0.2, 0.0]}  # the elbow almost straight
    ok, damped = ask(kinematics, namespace, "kinematics/inverse_velocity", near)
    assert ok
    assert (damped["damped"], damped["active"]) == (True, ["singularity"])
    assert np.abs(damped["residual"]).max() > 1e-3  # what the damping gave up


def test_rrbot_takes_a_twist_and_qp_within_its_urdf_limits(
    kinematics: zenoh.Session, namespace: str
) -> None:
    q = [0.3, 1.2, 1.0]
    ok, linear = ask(
        kinematics, namespace, "kinematics/inverse_velocity", {"q": q, "velocity": [0, 0.2, 0]}
    )
    assert ok
    twist = {"q": q, "twist": [0, 0.2, 0, 0, 0, 0]}  # rrbot's default rows: the linear three
    ok, same = ask(kinematics, namespace, "kinematics/inverse_velocity", twist)
    assert ok
    assert same["qdot"] == pytest.approx(linear["qdot"], abs=1e-12)
    fast = {"q": q, "velocity": [0.0, 5.0, 0.0], "method": "qp"}
    ok, qp = ask(kinematics, namespace, "kinematics/inverse_velocity", fast)
    assert ok
    assert 0.0 < qp["scale"] < 1.0
    assert "scaling" in qp["active"]
    assert any(a.startswith("velocity_limit:joint") for a in qp["active"])
    assert np.all(np.abs(qp["qdot"]) <= np.array([2.0, 2.0, 10.0]) + 1e-9)  # rrbot.urdf's limits
    moved = default_kinematics().forward_velocity(q, qp["qdot"])[:3]
    assert moved == pytest.approx([0.0, 5.0 * qp["scale"], 0.0], abs=1e-9)


def test_joint_states_of_another_chain_are_refused(
    own_kinematics: tuple[zenoh.Session, str], caplog: pytest.LogCaptureFixture
) -> None:
    kinematics, namespace = own_kinematics
    ask(kinematics, namespace, "kinematics/forward_position", {})  # it follows the states now
    _token, source = as_simulator(kinematics, namespace)
    panda = at_rest(5, [0.0] * 7, names=[f"panda_joint{i}" for i in range(1, 8)])
    renamed = at_rest(6, [0.0, 0.0, 0.5], names=["a", "b", "c"])
    for _ in range(250):  # until the subscription has reached the publisher: well under 5 s
        for state in (panda, renamed):
            kinematics.put(JOINT_STATES.key_in(namespace), encode(state), attachment=source)
        if "another chain" in caplog.text:
            break
        time.sleep(0.02)
    ok, reply = ask(kinematics, namespace, "kinematics/forward_position", {})
    assert not ok
    assert "no joint state yet" in str(reply["error"])
    assert "ignoring joint states of another chain" in caplog.text
    assert "serves ['joint1', 'joint2', 'joint3']" in caplog.text


def test_rrbot_keeps_the_closed_form_solutions_that_turn_the_tool_as_asked(
    kinematics: zenoh.Session, namespace: str
) -> None:
    closed = default_kinematics()
    q = np.array([0.3, 1.2, 1.0])
    position, pose = closed.forward_position(q)
    turned = quaternion_from_matrix(pose[:3, :3]).tolist()
    body = {"position": position.tolist(), "orientation": turned}
    ok, reply = ask(kinematics, namespace, "kinematics/inverse_position", body)
    assert ok
    assert reply["solutions"] == [pytest.approx(q.tolist(), abs=1e-12)]  # the other elbow is off
    body["orientation"] = [0.0, 0.0, 0.0, 1.0]
    ok, reply = ask(kinematics, namespace, "kinematics/inverse_position", body)
    assert not ok
    assert "closed-form solutions there turns the tool" in str(reply["error"])
