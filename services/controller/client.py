"""The controller's client of the kinematics service: inverse velocity, failing fast while the
service is gone."""

from __future__ import annotations

import logging
from typing import cast

import zenoh

from velkin.controller.period import KinematicsUnavailable
from velkin.robot.kinematics import InverseMethod
from velkin.schemas.base import Vectors3, decode, encode
from velkin.schemas.kinematics import INVERSE_VELOCITY, InverseVelocityReply, InverseVelocityRequest
from velkin.transport.rpc import error_text
from velkin.transport.streams import LiveSources

log = logging.getLogger("velkin.controller")
JSON = zenoh.Encoding.APPLICATION_JSON


class KinematicsClient:
    """Inverse velocity through the kinematics service, failing fast while that service is gone."""

    def __init__(self, session: zenoh.Session, namespace: str, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.querier = session.declare_querier(
            INVERSE_VELOCITY.key_in(namespace), timeout=timeout_s
        )
        self.services = LiveSources(session, namespace, "kinematics")

    @property
    def available(self) -> bool:
        """Whether a kinematics service holds its liveliness token."""
        return bool(self.services.live)

    def __call__(self, q: list[float], velocity: list[float], method: InverseMethod) -> list[float]:
        if not self.available:
            raise KinematicsUnavailable("the kinematics service is not running")
        request = InverseVelocityRequest(
            q=cast(Vectors3, q), velocity=cast(Vectors3, velocity), method=method
        )
        for reply in self.querier.get(payload=encode(request), encoding=JSON):
            if reply.ok is not None:
                return decode(reply.ok.payload.to_bytes(), InverseVelocityReply).qdot
            if reply.err is not None:
                raise KinematicsUnavailable(error_text(reply.err.payload.to_bytes()))
        raise KinematicsUnavailable(f"no reply within {self.timeout_s} s")
