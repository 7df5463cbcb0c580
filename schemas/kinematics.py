"""Messages of the kinematics service (`velkin kinematics`), under `NS/kinematics/`.

Every `q` may be one configuration [q1, q2, q3] (rad, rad, m) or a batch [[q1, q2, q3], ...]; the
reply's arrays then carry a leading N. Omit `q` to use the latest joint state the service has seen.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from velkin.schemas.base import (
    Endpoint,
    Message,
    Request,
    Vectors3,
    array_schema,
    batchable,
    check_vectors3,
)

Configurations = Annotated[list[Any], batchable(array_schema(3), "q used: [q1, q2, q3], or N")]
Scalars = Annotated[
    float | list[float], batchable({"type": "number"}, "one number, or N for a batch")
]
OptionalScalars = Annotated[
    float | list[float | None] | None,
    batchable({"type": ["number", "null"]}, "one number (null: infinite), or N for a batch"),
]


class ForwardPositionRequest(Request, kw_only=True):
    """q -> tool position."""

    q: Vectors3 | None = None

    def __post_init__(self) -> None:
        check_vectors3("q", self.q)


class ForwardPositionReply(Message, kw_only=True):
    """Tool position (m) and the 4x4 world_from_tool transform (or N of each)."""

    position: Annotated[list[Any], batchable(array_schema(3), "tool position (m)")]
    world_from_tool: Annotated[list[Any], batchable(array_schema(4, 4), "tool pose, row-major")]
    q: Configurations


class InversePositionRequest(Request, kw_only=True):
    """Tool position -> every joint solution."""

    position: Vectors3

    def __post_init__(self) -> None:
        check_vectors3("position", self.position)


class InversePositionReply(Message, kw_only=True):
    """Every solution, q2 >= 0 first: two inside the workspace, one on its boundary.

    For a batch, `solutions` holds one such list per position.
    """

    solutions: Annotated[
        list[Any],
        batchable(
            {"type": "array", "items": array_schema(3), "minItems": 1, "maxItems": 2},
            "the solutions [[q1, q2, q3], ...]",
        ),
    ]


class JacobianRequest(Request, kw_only=True):
    """q -> geometric Jacobian."""

    q: Vectors3 | None = None

    def __post_init__(self) -> None:
        check_vectors3("q", self.q)


class JacobianReply(Message, kw_only=True):
    """The 6x3 Jacobian (rows vx, vy, vz, wx, wy, wz) and the conditioning of its linear block."""

    jacobian: Annotated[list[Any], batchable(array_schema(6, 3), "rows vx, vy, vz, wx, wy, wz")]
    manipulability: Scalars
    condition_number: OptionalScalars
    singular_values: Annotated[list[Any], batchable(array_schema(3), "of the linear block")]
    q: Configurations


class ForwardVelocityRequest(Request, kw_only=True):
    """(q, qdot) -> tool twist."""

    q: Vectors3 | None = None
    qdot: Vectors3

    def __post_init__(self) -> None:
        check_vectors3("q", self.q)
        check_vectors3("qdot", self.qdot)


class ForwardVelocityReply(Message, kw_only=True):
    """Twist (vx, vy, vz in m/s, wx, wy, wz in rad/s)."""

    twist: Annotated[list[Any], batchable(array_schema(6), "vx, vy, vz, wx, wy, wz")]
    q: Configurations


class InverseVelocityRequest(Request, kw_only=True):
    """(q, linear tool velocity in m/s) -> qdot."""

    q: Vectors3 | None = None
    velocity: Vectors3
    method: Literal["exact", "damped"] = "damped"

    def __post_init__(self) -> None:
        check_vectors3("q", self.q)
        check_vectors3("velocity", self.velocity)


class InverseVelocityReply(Message, kw_only=True):
    """Joint velocities, how near to singular q is, and whether damping changed the result."""

    qdot: Annotated[list[Any], batchable(array_schema(3), "rad/s, rad/s, m/s")]
    condition_number: OptionalScalars
    manipulability: Scalars
    damped: Annotated[bool | list[bool], batchable({"type": "boolean"}, "damping was used")]
    damping: Scalars
    method: Literal["exact", "damped"]
    q: Configurations


FORWARD_POSITION = Endpoint(
    "kinematics/forward_position", ForwardPositionRequest, ForwardPositionReply
)
INVERSE_POSITION = Endpoint(
    "kinematics/inverse_position", InversePositionRequest, InversePositionReply
)
JACOBIAN = Endpoint("kinematics/jacobian", JacobianRequest, JacobianReply)
FORWARD_VELOCITY = Endpoint(
    "kinematics/forward_velocity", ForwardVelocityRequest, ForwardVelocityReply
)
INVERSE_VELOCITY = Endpoint(
    "kinematics/inverse_velocity", InverseVelocityRequest, InverseVelocityReply
)

ENDPOINTS = (FORWARD_POSITION, INVERSE_POSITION, JACOBIAN, FORWARD_VELOCITY, INVERSE_VELOCITY)
