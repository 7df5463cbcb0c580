"""The controller's loop on a real Zenoh session: which joint states it answers."""

from __future__ import annotations

import json
import threading
import time

import zenoh

from velkin.controller.loop import ControlLoop
from velkin.controller.pid import PidCore
from velkin.controller.profiles import ControllerConfig, velkin_profile
from velkin.robot.kinematics import default_kinematics
from velkin.robot.rigid_body import RigidBody
from velkin.schemas import controller
from velkin.schemas.base import encode
from velkin.schemas.sim import JointState
from velkin.transport.streams import wait_for_subscribers


def state(seq: int, stamp_ns: int) -> bytes:
    return encode(
        JointState(
            seq=seq,
            stamp_ns=stamp_ns,
            sim_time_s=seq * 0.001,
            position=[0.0, 1.5, 1.0],
            velocity=[0.0, 0.0, 0.0],
            effort=[0.0, 0.0, 0.0],
        )
    )


def test_every_state_of_the_stream_is_answered_in_order_whatever_its_seq(
    session_pair: tuple[zenoh.Session, zenoh.Session], namespace: str
) -> None:
    """The stream is in order: a state is never dropped for its `seq` (a forged 2**62 once made
    the controller drop every real state after it), and the same state twice is answered once."""
    server, client = session_pair
    answered: list[int] = []
    heard = threading.Event()

    def on_reference(sample: zenoh.Sample) -> None:
        answered.append(json.loads(sample.payload.to_bytes())["seq"])
        heard.set()

    client.declare_subscriber(controller.REFERENCE.key_in(namespace), on_reference)
    with RigidBody() as dynamics:
        core = PidCore(
            velkin_profile(),
            default_kinematics(),
            dynamics,
        )
        loop = ControlLoop(server, namespace, core, ControllerConfig(velkin_profile()))
        assert wait_for_subscribers([loop.reference_publisher], 5.0) == 1
        for seq, stamp_ns in ((5, 2_000), (2**62, 2**62), (6, 2_500), (6, 2_500), (0, 9_000)):
            loop.handle(state(seq, stamp_ns))
        deadline = time.monotonic() + 5.0
        while len(answered) < 4 and time.monotonic() < deadline:
            heard.wait(0.1)
        time.sleep(0.2)  # anything more would have come by now
    assert answered == [5, 2**62, 6, 0]
