"""What every message shares: the base classes, vector types, encoding, and key descriptors.

JSON on the wire (UTF-8, `application/json`), so that any Zenoh client in any language can talk to
velkin; msgspec checks types and shapes while it decodes, and rejects NaN and infinities (JSON has
neither).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Generic, TypeVar

import msgspec

#: The namespace every key lives under unless a process is told another.
DEFAULT_NAMESPACE = "rrbot"


def alive_key(
    namespace: str, service: str, session_id: str | None = None, run_id: str | None = None
) -> str:
    """The liveliness token a service declares when it is ready:
    `NS/alive/<service>/<session id>[/<run id>]` (the session id tells instances apart; the run
    id, which stack started the process: `velkin up` waits for its own processes' tokens)."""
    key = f"{namespace}/alive/{service}"
    if session_id is None:
        return key
    return f"{key}/{session_id}" if run_id is None else f"{key}/{session_id}/{run_id}"


def alive_pattern(namespace: str, service: str = "*") -> str:
    """Every liveliness token under a namespace, or one service's."""
    return f"{namespace}/alive/{service}/**"


def parse_alive_key(key: str, namespace: str) -> tuple[str, str | None]:
    """(service, session id or None) of a liveliness token under `namespace`."""
    chunks = key.removeprefix(f"{namespace}/alive/").split("/")
    return chunks[0], chunks[1] if len(chunks) > 1 else None


def run_of_alive_key(key: str, namespace: str) -> str | None:
    """The run id of a liveliness token under `namespace`, or None when it names none."""
    chunks = key.removeprefix(f"{namespace}/alive/").split("/")
    return chunks[2] if len(chunks) > 2 else None


def trace_prefix(namespace: str) -> str:
    """What every trace key begins with: traces are `NS/trace/<service>/<query>`."""
    return f"{namespace}/trace/"


def trace_pattern(namespace: str) -> str:
    """Every trace of service calls under a namespace."""
    return trace_prefix(namespace) + "**"


#: No request may be larger than this.
MAX_REQUEST_BYTES = 1 << 20
#: No Zenoh message velkin sends or receives may be larger than this: set as the transport's own
#: limit in every session, because Zenoh receives a whole message before the application can
#: look at its size (one 100 MB query grew a service by ~250 MB, and the router by ~240 MB). Room
#: for the largest reply: a batch of Jacobians is about 12 times the size of its request.
MAX_MESSAGE_BYTES = 16 * MAX_REQUEST_BYTES

#: The largest number a message carries (a gain, an effort, a duration): the one owner of 1e6.
LARGEST_NUMBER = 1e6
#: Any number a request may carry: finite (JSON has no NaN or infinity) and at most
#: LARGEST_NUMBER in size, so that no arithmetic on it overflows to an infinity.
Number = Annotated[float, msgspec.Meta(ge=-LARGEST_NUMBER, le=LARGEST_NUMBER)]
#: A wall-clock stamp. It is above 2**53, where doubles no longer hold every integer.
StampNs = Annotated[
    int,
    msgspec.Meta(
        description="wall clock, ns since the Unix epoch; above 2**53, so a reader that parses "
        "JSON numbers as doubles (JavaScript: Foxglove, browsers) gets it ~100 ns off: parse it "
        "as a big integer, or order by seq and sim_time_s"
    ),
]
Vector3 = Annotated[list[Number], msgspec.Meta(min_length=3, max_length=3)]
Vector4 = Annotated[list[float], msgspec.Meta(min_length=4, max_length=4)]
Vector6 = Annotated[list[float], msgspec.Meta(min_length=6, max_length=6)]
Matrix4 = Annotated[list[Vector4], msgspec.Meta(min_length=4, max_length=4)]
#: One configuration [q1, q2, q3] or a batch [[q1, q2, q3], ...]; the shape is checked on decode.
Vectors3 = Annotated[
    list[Number | Vector3],
    msgspec.Meta(
        min_length=1,
        description="one vector [a, b, c], or a batch of them [[a, b, c], ...]",
    ),
]
PositiveSeconds = Annotated[float, msgspec.Meta(gt=0.0, le=LARGEST_NUMBER)]
NonNegativeSeconds = Annotated[float, msgspec.Meta(ge=0.0, le=LARGEST_NUMBER)]
#: The most joints a chain may have: far more than any serial arm, few enough to bound a message.
MAX_JOINTS = 64
#: One value per joint of the chain, in the order of the robot's joint names (rad or m, per s, ...).
JointVector = Annotated[
    list[Number],
    msgspec.Meta(min_length=1, max_length=MAX_JOINTS, description="one entry per chain joint"),
]
#: One vector, or a batch of them [[...], ...]; the shape is checked on decode, the length by
#: the service that knows the robot.
Vectors = Annotated[
    list[Number | JointVector],
    msgspec.Meta(
        min_length=1,
        description="one vector [a, b, ...], or a batch of them [[a, b, ...], ...]",
    ),
]


def array_schema(*shape: int) -> dict[str, Any]:
    """JSON Schema of a nested array of numbers with a fixed shape, e.g. (6, 3)."""
    schema: dict[str, Any] = {"type": "number"}
    for size in reversed(shape):
        schema = {"type": "array", "items": schema, "minItems": size, "maxItems": size}
    return schema


def batchable(item: dict[str, Any], description: str) -> msgspec.Meta:
    """Schema of a reply field that holds one item, or a list of N items for a batch request."""
    return msgspec.Meta(
        description=description,
        extra_json_schema={"anyOf": [item, {"type": "array", "items": item}]},
    )


class Message(msgspec.Struct, kw_only=True):
    """Base of every message that crosses the wire."""


class Request(Message, kw_only=True, forbid_unknown_fields=True):
    """Base of every request: an unknown field (a typo) is an error, never silently ignored."""


#: When a command or reset is to take effect, in simulation seconds.
AtSimTime = Annotated[
    float,
    msgspec.Meta(
        ge=0.0,
        le=1e9,
        description="simulation time (s) to take effect at: the first control period that "
        "begins at or after it; now (the next period) when left out",
    ),
]


class Scheduled(Request, kw_only=True):
    """Base of every request that changes what the arm does: it may name when."""

    at_sim_time_s: AtSimTime | None = None


class ErrorReply(Message, kw_only=True):
    """The body of every error reply."""

    error: str


M = TypeVar("M", bound=Message)
Q = TypeVar("Q", bound=Request)
R = TypeVar("R", bound=Message)


#: What a vector's entries may be (bool, a subclass of int, is not a number here).
_NUMBER = (int, float)


def _all_numbers(values: list[Any]) -> bool:
    """Whether every entry is a number (a list of those that are not: a request's vectors are
    checked on every query, where all() over a generator making `int | float` at each entry cost
    twice as much)."""
    return not [v for v in values if not isinstance(v, _NUMBER) or v.__class__ is bool]


def check_vectors3(name: str, value: list[float | list[float]] | None) -> None:
    """Raise ValueError unless value is None, one vector of 3 or a non-empty list of them."""
    if value is None:
        return
    flat = _all_numbers(value)
    nested = not [v for v in value if not isinstance(v, list)]
    if not ((flat and len(value) == 3) or (nested and value)):
        raise ValueError(f"`{name}` must be [a, b, c] or a list of such triples")


def check_vectors(name: str, value: list[float | list[float]] | None) -> None:
    """Raise ValueError unless value is None, one vector, or a non-empty list of vectors."""
    if value is None:
        return
    flat = _all_numbers(value)
    nested = not [v for v in value if not isinstance(v, list)]
    if not (flat or (nested and value)):
        raise ValueError(f"`{name}` must be one vector [a, b, ...] or a list of such vectors")


def encode(message: Message) -> bytes:
    """JSON bytes of a message."""
    return msgspec.json.encode(message)


def decode(data: bytes, kind: type[M]) -> M:
    """A message of the given class from JSON, whatever the bytes are.

    Raises msgspec.DecodeError (or its subclass ValidationError) and nothing else: JSON nested
    deeper than msgspec can follow raises RecursionError inside msgspec (one 2 KB message did, on
    a field it was only skipping), which would otherwise escape every `except` and kill the thread
    that decodes.
    """
    try:
        return msgspec.json.decode(data, type=kind)
    except RecursionError:
        raise msgspec.DecodeError("JSON is nested too deeply to decode") from None


def is_json(data: bytes) -> bool:
    """Whether the bytes are one JSON value (of any depth msgspec can follow)."""
    try:
        msgspec.json.decode(data)
    except (msgspec.DecodeError, RecursionError):
        return False
    return True


@dataclass(frozen=True)
class Topic(Generic[M]):
    """A published stream: its key (below the namespace) and its message class."""

    key: str
    message: type[M]

    def key_in(self, namespace: str) -> str:
        return f"{namespace}/{self.key}"


@dataclass(frozen=True)
class Endpoint(Generic[Q, R]):
    """A queryable: its key `<service>/<query>` (below the namespace), request and reply classes."""

    key: str
    request: type[Q]
    reply: type[R]
    #: Whether a call moves the arm or changes what the service does (a command, a reset, gains):
    #: such a queryable answers only a query on its own key, never a wildcard (`get NS/**` with
    #: `{}` once stopped a moving arm).
    actuates: bool = False

    @property
    def service(self) -> str:
        return self.key.split("/")[0]

    @property
    def query(self) -> str:
        return self.key.split("/", 1)[1]

    def key_in(self, namespace: str) -> str:
        return f"{namespace}/{self.key}"

    def trace_key_in(self, namespace: str) -> str:
        """Where the service publishes each call it answered."""
        return trace_prefix(namespace) + self.key
