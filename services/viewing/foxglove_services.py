"""velkin's queryables as Foxglove services, and the controller's gains as Foxglove parameters.

Each request endpoint of velkin's schemas (`controller/joint_velocity`, `sim/status`, ...) is a
Foxglove service of the same name whose request and response schemas are velkin's JSON Schemas.
A call is decoded into its request class here first, so that a bad body (not JSON, an unknown
field, a wrong type) fails with velkin's own text before anything reaches Zenoh; a good one is
forwarded to `NS/<key>` and the service's reply body goes back as it came. An exception raised in
a handler is what the SDK turns into a `serviceCallFailure` (its message `ServiceCallFailed: ...`),
and the server goes on serving.

The gains (`controller/gains`) are the parameters `controller/gains/<field>`: getting them reads
the gains in force; setting kp, ki, kd, saturation, deadband or feedforward sends a gains command.
A set the controller refuses changes nothing; why is the parameter `controller/gains/error` in
the reply, which goes to the client that asked only. Without --foxglove-control (read-only) the
endpoints that actuate are not served and the gains cannot be set.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import msgspec
import zenoh
from foxglove import MessageSchema, Schema, Service, ServiceRequest, ServiceSchema
from foxglove.websocket import (
    AnyNativeParameterValue,
    ChannelView,
    Client,
    Parameter,
    ServerListener,
)

from velkin.schemas import ENDPOINTS, json_schema_text
from velkin.schemas import controller as control
from velkin.schemas.base import Endpoint, Message
from velkin.transport.rpc import (
    NoReply,
    RemoteError,
    ServiceError,
    call,
    call_raw,
    decode_request,
    error_text,
)

log = logging.getLogger("velkin.foxglove")

GAINS_PREFIX = "controller/gains/"
ERROR_PARAMETER = GAINS_PREFIX + "error"  # in a reply: why the gains were not read or set
READ_ONLY = "velkin foxglove serves read-only (start it with --foxglove-control to set them)"
#: The GainsReply fields a client may set (the others say what the controller runs).
SETTABLE_GAINS = ("kp", "ki", "kd", "saturation", "deadband", "feedforward")


class ServiceCallFailed(Exception):
    """A Foxglove service call velkin cannot answer; its text is what the client is shown."""


def message_schema(kind: type[Message]) -> MessageSchema:
    """A velkin message class as a Foxglove JSON message schema."""
    schema = Schema(name=kind.__name__, encoding="jsonschema", data=json_schema_text(kind).encode())
    return MessageSchema(encoding="json", schema=schema)


def forward(
    session: zenoh.Session,
    namespace: str,
    endpoint: Endpoint[Any, Any],
    payload: bytes,
    *,
    timeout_s: float,
) -> bytes:
    """The reply body of `endpoint` to `payload`, or ServiceCallFailed saying what went wrong."""
    try:
        decode_request(payload, endpoint.request)
        ok, body = call_raw(
            session, endpoint.key_in(namespace), payload or b"{}", timeout_s=timeout_s
        )
    except ServiceError as error:
        raise ServiceCallFailed(f"{endpoint.key}: {error}") from None
    except NoReply as error:
        raise ServiceCallFailed(str(error)) from None
    if not ok:
        raise ServiceCallFailed(f"{endpoint.key}: {error_text(body)}")
    return body


def velkin_services(
    session: zenoh.Session, namespace: str, *, timeout_s: float, with_control: bool
) -> list[Service]:
    """Every velkin request endpoint as a Foxglove service that forwards to it over Zenoh; those
    that actuate (Endpoint.actuates) only `with_control`."""

    def handler_of(endpoint: Endpoint[Any, Any]) -> Callable[[ServiceRequest], bytes]:
        def handle(request: ServiceRequest) -> bytes:
            return forward(session, namespace, endpoint, request.payload, timeout_s=timeout_s)

        return handle

    return [
        Service(
            endpoint.key,
            schema=ServiceSchema(
                endpoint.request.__name__,
                request=message_schema(endpoint.request),
                response=message_schema(endpoint.reply),
            ),
            handler=handler_of(endpoint),
        )
        for endpoint in ENDPOINTS
        if with_control or not endpoint.actuates
    ]


def gains_parameters(gains: control.GainsReply) -> list[Parameter]:
    """The gains in force as parameters `controller/gains/<field>`, the reference limits as
    `controller/gains/limits/<field>` (a parameter holds no object; one not said is left out)."""
    values: dict[str, Any] = msgspec.to_builtins(gains)
    values.pop("command_id", None)
    for name, value in (values.pop("limits", None) or {}).items():
        values[f"limits/{name}"] = value
    return [
        Parameter(GAINS_PREFIX + name, value=value)
        for name, value in values.items()
        if value is not None
    ]


def error_parameter(text: str) -> Parameter:
    """What went wrong, as a parameter of the reply: the reply goes to the client that asked
    only (a status would go to every client)."""
    return Parameter(ERROR_PARAMETER, value=text)


def gains_request(parameters: list[Parameter]) -> control.GainsRequest:
    """The gains command that sets `parameters`, or ServiceError naming what is wrong."""
    fields: dict[str, AnyNativeParameterValue | None] = {}
    for parameter in parameters:
        name = parameter.name.removeprefix(GAINS_PREFIX)
        if not parameter.name.startswith(GAINS_PREFIX) or name not in SETTABLE_GAINS:
            raise ServiceError(
                f"{parameter.name} cannot be set; settable: "
                + ", ".join(GAINS_PREFIX + n for n in SETTABLE_GAINS)
            )
        fields[name] = parameter.get_value()
    return decode_request(msgspec.json.encode(fields), control.GainsRequest)


class Listener(ServerListener):
    """The server's callbacks: gains as parameters, and subscriptions reported to `subscribed`."""

    def __init__(
        self,
        session: zenoh.Session,
        namespace: str,
        *,
        timeout_s: float,
        subscribed: Callable[[str], None],
        with_control: bool,
    ) -> None:
        self.session, self.namespace, self.timeout_s = session, namespace, timeout_s
        self.subscribed, self.with_control = subscribed, with_control

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:  # noqa: ARG002
        self.subscribed(channel.topic)

    def on_get_parameters(
        self,
        client: Client,  # noqa: ARG002
        param_names: list[str],
        request_id: str | None = None,  # noqa: ARG002
    ) -> list[Parameter]:
        try:
            gains = call(
                self.session,
                self.namespace,
                control.GAINS,
                control.GainsRequest(),
                timeout_s=self.timeout_s,
            )
        except (NoReply, RemoteError) as error:
            return [error_parameter(f"cannot read the gains: {error}")]
        found = gains_parameters(gains)
        return [p for p in found if not param_names or p.name in param_names]

    def on_set_parameters(
        self,
        client: Client,
        parameters: list[Parameter],
        request_id: str | None = None,  # noqa: ARG002
    ) -> list[Parameter]:
        if not self.with_control:
            return [
                error_parameter(f"gains not set: {READ_ONLY}"),
                *self.on_get_parameters(client, []),
            ]
        try:
            request = gains_request(parameters)
            gains = call(
                self.session, self.namespace, control.GAINS, request, timeout_s=self.timeout_s
            )
        except (ServiceError, NoReply, RemoteError) as error:
            log.warning("gains not set from Foxglove: %s", error)
            return [error_parameter(f"gains not set: {error}"), *self.on_get_parameters(client, [])]
        log.info("gains set from Foxglove: %s", [p.name for p in parameters])
        return gains_parameters(gains)
