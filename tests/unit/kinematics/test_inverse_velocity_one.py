"""The kinematics service's answer for one configuration (inverse_velocity_one.inverted_one,
without a batch's arrays) is the general path's (inverse_velocity.inverted, the batch's) for every
method: the same reply to the byte, the same error text, at configurations across the limits and
near singular ones, with and without the previous velocity and acceleration limits."""

from __future__ import annotations

import numpy as np
import pytest

from velkin.kinematics.conditioning import LINEAR, chosen_axes
from velkin.kinematics.config import KinematicsConfig
from velkin.kinematics.inverse_velocity import inverted
from velkin.kinematics.inverse_velocity_one import inverted_one
from velkin.kinematics.served import ServedChain
from velkin.robot.catalog import load_model
from velkin.schemas import kinematics as msg
from velkin.schemas.base import encode
from velkin.transport.rpc import ServiceError

CONFIG = KinematicsConfig()


def requests(
    served: ServedChain, rng: np.random.Generator, count: int, method: str
) -> list[dict[str, object]]:
    """Requests over the whole range: a third near the position limits, a few at q = 0 (a
    stretched arm: singular rows), twists and linear velocities, some rows, acceleration limits
    and previous velocities."""
    model = served.model
    lower, upper = np.array(model.position_lower), np.array(model.position_upper)
    lower, upper = np.maximum(lower, -2 * np.pi), np.minimum(upper, 2 * np.pi)
    made: list[dict[str, object]] = []
    for index in range(count):
        q = rng.uniform(lower, upper)
        if index % 3 == 0:
            q = np.where(rng.random(q.size) < 0.5, lower + 1e-3, upper - 1e-3)
        if index % 17 == 0:
            q = np.zeros(q.size)
        body: dict[str, object] = {"q": q.tolist(), "method": method, "dt_s": 0.001}
        if index % 2:
            body["twist"] = rng.uniform(-0.3, 0.3, 6).tolist()
        else:
            body["velocity"] = rng.uniform(-0.2, 0.2, 3).tolist()
        if index % 5 == 0:
            body["axes"] = sorted(rng.choice(["vx", "vy", "vz", "wx", "wy", "wz"], 3, False))
        if index % 4 == 0:
            body["qdot_prev"] = rng.uniform(-0.5, 0.5, q.size).tolist()
        if index % 7 == 0:
            body["acceleration_limit"] = rng.uniform(0.5, 10.0, q.size).tolist()
        made.append(body)
    return made


def answers(served: ServedChain, body: dict[str, object]) -> tuple[bytes | None, bytes]:
    """(inverted_one's reply, the general path's reply), each encoded, or the error raised."""
    request = msg.InverseVelocityRequest(**body)  # type: ignore[arg-type]
    q = np.array(body["q"], dtype=np.float64)
    linear = request.velocity is not None
    axes = chosen_axes(request.axes, LINEAR if linear else served.default_axes)
    results: list[bytes | None] = []
    for path in (inverted_one, inverted):
        try:
            reply = path(served, CONFIG, q, request, axes)
            results.append(None if reply is None else encode(reply))
        except ServiceError as error:
            results.append(f"error: {error}".encode())
    one, general = results
    assert general is not None
    return one, general


@pytest.mark.parametrize("method", ["qp", "damped", "exact"])
@pytest.mark.parametrize("robot", ["panda", "xarm6", "rrbot"])
def test_one_configurations_reply_is_the_batch_paths(robot: str, method: str) -> None:
    served = ServedChain.of(load_model(robot))
    rng = np.random.default_rng(25)
    singular = scaled = refused = 0
    for body in requests(served, rng, 300, method):
        one, general = answers(served, body)
        assert one == general, body
        singular += b'"singularity"' in general
        scaled += b'"scaling"' in general
        refused += general.startswith(b"error: ")
    print(f"\n{robot} {method}: {singular} singular, {scaled} scaled, {refused} refused of 300")
    if method == "qp":
        assert scaled > 0, "some answers were held back by a limit"
    if robot != "rrbot":  # rrbot's stretched arm is out of its joint 3 range
        assert singular + refused > 0, "some configurations were near singular"


def test_its_errors_are_the_general_paths_word_for_word() -> None:
    served = ServedChain.of(load_model("panda"))
    q = [0.0] * 7
    bodies: list[dict[str, object]] = [
        {"q": q, "twist": [0.1] * 6, "method": "qp", "qdot_prev": [0.0] * 3},
        {"q": q, "twist": [0.1] * 6, "method": "qp", "acceleration_limit": [1.0] * 6},
        {  # both wrong: the same one is named first
            "q": q,
            "twist": [0.1] * 6,
            "method": "qp",
            "qdot_prev": [0.0] * 3,
            "acceleration_limit": [1.0] * 6,
        },
    ]
    for body in bodies:
        one, general = answers(served, body)
        assert general.startswith(b"error: `"), general
        assert one == general
    assert answers(served, {"q": q, "twist": [[0.1] * 6], "method": "qp"})[0] is None, (
        "a batch of one twist goes to the general path, which says how it fits q"
    )
