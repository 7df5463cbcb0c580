"""The controller's loop on a real Zenoh session: which joint states it answers."""

from __future__ import annotations

import json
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
    the controller drop every real state after it), and the same state twice is answered once.
    What the loop answered is its own last reference after each state; the references heard
    over Zenoh come in that order (the reference stream drops a sample rather than wait, so
    under load some may not come)."""
    server, client = session_pair
    heard: list[int] = []

    def on_reference(sample: zenoh.Sample) -> None:
        heard.append(json.loads(sample.payload.to_bytes())["seq"])

    client.declare_subscriber(controller.REFERENCE.key_in(namespace), on_reference)
    answered: list[int] = []
    with RigidBody() as dynamics:
        core = PidCore(
            velkin_profile(),
            default_kinematics(),
            dynamics,
        )
        loop = ControlLoop(server, namespace, core, ControllerConfig(velkin_profile()))
        assert wait_for_subscribers([loop.reference_publisher], 5.0) == 1
        last = None
        for seq, stamp_ns in ((5, 2_000), (2**62, 2**62), (6, 2_500), (6, 2_500), (0, 9_000)):
            loop.handle(state(seq, stamp_ns))
            if core.last_reference is not last:
                last = core.last_reference
                assert last is not None
                answered.append(last.seq)
        deadline = time.monotonic() + 5.0
        while heard[-1:] != [0] and time.monotonic() < deadline:
            time.sleep(0.01)
    assert answered == [5, 2**62, 6, 0]
    assert heard == [seq for seq in answered if seq in heard]
    assert heard  # the references go out
