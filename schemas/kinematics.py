"""Messages of the kinematics service (`velkin kinematics`), under `NS/kinematics/`.

Every `q` (and `qdot`, `qdot_prev`) may be one configuration, a value per joint of the chain in
the order of its joint names (rad for revolute joints, m for prismatic ones), or a batch of them
[[...], ...]; the reply's arrays then carry a leading N. A vector of another length than the
chain's is refused with the expected length and the joint names. Omit `q` to use the latest joint
state the service has seen.

Tool rows are named `vx, vy, vz, wx, wy, wz` (m/s, rad/s), in the base link's frame, at the tool
frame's origin. `axes` names the rows that are controlled; the others are free. Unless a request
names them: the linear rows for a `velocity`, and for everything else the robot's default, all six
for a chain of six joints or more and the linear three for a shorter one (rrbot), so that rrbot's
`manipulability`, `condition_number` and `singular_values` stay those of the linear block.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, get_args

import msgspec

from velkin.schemas.base import (
    Endpoint,
    JointVector,
    Message,
    PositiveSeconds,
    Request,
    Vectors,
    Vectors3,
    array_schema,
    batchable,
    check_vectors,
    check_vectors3,
)

Axis = Literal["vx", "vy", "vz", "wx", "wy", "wz"]
#: The rows of a twist, in order: linear (m/s) then angular (rad/s). The one owner in schemas/
#: (velkin.robot.diffik.AXES is its copy: robot/ imports no schemas; a test ties the two).
TWIST_AXES: tuple[Axis, ...] = get_args(Axis)
Axes = Annotated[
    list[Axis],
    msgspec.Meta(min_length=1, max_length=6, description="controlled tool rows, e.g. [vx, vy, vz]"),
]
InverseMethod = Literal["exact", "damped", "qp"]
#: How many positions one numerical inverse position request may hold: each takes 10 to 100 ms.
MAX_NUMERICAL_TARGETS = 32

_JOINTS = {"type": "array", "items": {"type": "number"}}
Configurations = Annotated[list[Any], batchable(_JOINTS, "q used: a value per joint, or N")]
Scalars = Annotated[
    float | list[float], batchable({"type": "number"}, "one number, or N for a batch")
]
OptionalScalars = Annotated[
    float | list[float | None] | None,
    batchable({"type": ["number", "null"]}, "one number (null: infinite), or N for a batch"),
]
UsedAxes = Annotated[list[Axis], msgspec.Meta(description="the controlled rows, in vx..wz order")]


def rows_schema(rows: int) -> dict[str, Any]:
    """JSON Schema of a matrix of `rows` rows of any one length (a column per joint)."""
    return {"type": "array", "items": _JOINTS, "minItems": rows, "maxItems": rows}


def check_width(name: str, value: list[float | list[float]] | None, width: int, what: str) -> None:
    """Raise ValueError unless value is None, one vector of `width` or a non-empty list of them."""
    if value is None:
        return
    check_vectors(name, value)
    rows = [v for v in value if isinstance(v, list)]
    if any(len(row) != width for row in rows) or (not rows and len(value) != width):
        raise ValueError(f"`{name}` must be {width} numbers {what}, or a list of such")


class ForwardPositionRequest(Request, kw_only=True):
    """q -> tool pose."""

    q: Vectors | None = None

    def __post_init__(self) -> None:
        check_vectors("q", self.q)


class ForwardPositionReply(Message, kw_only=True):
    """Tool position (m), the 4x4 world_from_tool transform and the tool's orientation (or N of
    each)."""

    position: Annotated[list[Any], batchable(array_schema(3), "tool position (m)")]
    world_from_tool: Annotated[list[Any], batchable(array_schema(4, 4), "tool pose, row-major")]
    orientation: Annotated[
        list[Any], batchable(array_schema(4), "tool orientation, quaternion x, y, z, w (w >= 0)")
    ] = msgspec.field(default_factory=list)
    q: Configurations


class InversePositionRequest(Request, kw_only=True):
    """Tool position (and orientation, when given) -> every joint solution within the limits.

    rrbot's solutions are closed form (with an orientation, those of them that turn the tool to
    it, within 1e-6 rad); any other chain's are numerical (damped least squares from several
    seeds, velkin.robot.inverse_position), at most MAX_NUMERICAL_TARGETS positions a request.
    `orientation` is one quaternion x, y, z, w (normalised) for every position, or one each.
    """

    position: Vectors3
    orientation: Vectors | None = None

    def __post_init__(self) -> None:
        check_vectors3("position", self.position)
        check_width("orientation", self.orientation, 4, "[x, y, z, w]")


class InversePositionReply(Message, kw_only=True):
    """Every distinct solution found. rrbot's closed form: q2 >= 0 first, two inside the
    workspace, one on its boundary; numerical: sorted, first joint first.

    For a batch, `solutions` holds one such list per position.
    """

    solutions: Annotated[
        list[Any],
        batchable(
            {"type": "array", "items": _JOINTS, "minItems": 1}, "the solutions [[q1, ...], ...]"
        ),
    ]


class JacobianRequest(Request, kw_only=True):
    """q -> geometric Jacobian, and the conditioning of the rows `axes`."""

    q: Vectors | None = None
    axes: Axes | None = None

    def __post_init__(self) -> None:
        check_vectors("q", self.q)


class JacobianReply(Message, kw_only=True):
    """The 6xN Jacobian (rows vx, vy, vz, wx, wy, wz; a column per joint) and the conditioning
    of its controlled rows `axes` (rrbot's default: the linear block).

    manipulability is the product of their singular values: sqrt(det(Jc Jc^T)), or
    sqrt(det(Jc^T Jc)) where there are more rows than joints. Mixing linear and angular rows
    makes both it and the condition number depend on the units (m against rad).
    """

    jacobian: Annotated[list[Any], batchable(rows_schema(6), "rows vx, vy, vz, wx, wy, wz")]
    manipulability: Scalars
    condition_number: OptionalScalars
    singular_values: Annotated[
        list[Any], batchable(_JOINTS, "of the controlled rows, largest first")
    ]
    axes: UsedAxes = msgspec.field(default_factory=list)
    q: Configurations


class ForwardVelocityRequest(Request, kw_only=True):
    """(q, qdot) -> tool twist. One qdot for every q, or one per q."""

    q: Vectors | None = None
    qdot: Vectors

    def __post_init__(self) -> None:
        check_vectors("q", self.q)
        check_vectors("qdot", self.qdot)


class ForwardVelocityReply(Message, kw_only=True):
    """Twist (vx, vy, vz in m/s, wx, wy, wz in rad/s)."""

    twist: Annotated[list[Any], batchable(array_schema(6), "vx, vy, vz, wx, wy, wz")]
    q: Configurations


class InverseVelocityRequest(Request, kw_only=True):
    """(q, tool velocity) -> qdot: `twist` (6: m/s, rad/s) or `velocity` (3, linear, m/s: the
    twist (velocity, 0, 0, 0) on the linear rows unless `axes` says more), on the rows `axes`.

    `method`: "exact" (the minimum-norm exact inverse, J_c^+ v: refused where the controlled rows
    are singular or outnumber the joints), "damped" (damped least squares, damping only near
    singularities) or "qp" (velkin.robot.diffik: the largest share `scale` of the twist, along
    its direction, that keeps every joint within its URDF position and velocity limits, the
    position limits over `dt_s`). exact and damped are plain inversions, within no limits.

    A URDF has no acceleration limits: qp bounds |qdot - qdot_prev| by acceleration_limit dt_s
    only when `acceleration_limit` is given (qdot_prev then defaults to rest), else not at all.
    """

    q: Vectors | None = None
    velocity: Vectors3 | None = None
    twist: Vectors | None = None
    axes: Axes | None = None
    method: InverseMethod = "damped"
    dt_s: PositiveSeconds = 0.001
    qdot_prev: Vectors | None = None
    acceleration_limit: JointVector | None = None

    def __post_init__(self) -> None:
        check_vectors("q", self.q)
        check_vectors3("velocity", self.velocity)
        check_width("twist", self.twist, 6, "[vx, vy, vz, wx, wy, wz]")
        check_vectors("qdot_prev", self.qdot_prev)
        if (self.velocity is None) == (self.twist is None):
            raise ValueError("give exactly one of `velocity` (3, linear) and `twist` (6)")
        if self.acceleration_limit is not None and min(self.acceleration_limit) <= 0.0:
            raise ValueError("`acceleration_limit` must be > 0 for every joint")


class InverseVelocityReply(Message, kw_only=True):
    """Joint velocities, how near to singular q is (on the controlled rows), the damping used,
    and what of the twist could not be followed.

    `residual` is scale * v - J qdot on the rows `axes` (0 for an exact inverse; the damped part
    near a singularity); `active` names the limits that held qdot back ("velocity_limit:<joint>",
    "position_limit:<joint>", "acceleration_limit:<joint>"), "scaling" when the twist was scaled
    down, "singularity" when q is near singular, "off_direction" when no qdot within the bounds
    keeps the twist's direction.
    """

    qdot: Annotated[list[Any], batchable(_JOINTS, "a value per joint (rad/s or m/s)")]
    condition_number: OptionalScalars
    manipulability: Scalars
    damped: Annotated[bool | list[bool], batchable({"type": "boolean"}, "damping was used")]
    damping: Scalars
    method: InverseMethod
    axes: UsedAxes = msgspec.field(default_factory=list)
    scale: Annotated[
        float | list[float], batchable({"type": "number"}, "share of the twist followed, 0..1")
    ] = 1.0
    residual: Annotated[
        list[Any], batchable(_JOINTS, "scale * v - J qdot on the controlled rows")
    ] = msgspec.field(default_factory=list)
    active: Annotated[
        list[Any], batchable({"type": "array", "items": {"type": "string"}}, "what held qdot")
    ] = msgspec.field(default_factory=list)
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
