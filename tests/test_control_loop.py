"""The controller's loop on a real Zenoh session: which joint states it answers."""

from __future__ import annotations

import json
import threading
import time

import zenoh

from velkin.controller.core import ControllerCore
from velkin.controller.loop import ControlLoop
from velkin.controller.profiles import ControllerConfig, velkin_profile
from velkin.robot.dynamics import Dynamics
from velkin.robot.kinematics import default_kinematics
from velkin.schemas import controller
from velkin.schemas.base import encode
from velkin.schemas.sim import JointState
from velkin.stack.local_loop import LibraryKinematics
from velkin.transport.session import wait_for_subscribers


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


def test_an_older_state_is_not_answered_but_a_restarted_simulators_is(
    session_pair: tuple[zenoh.Session, zenoh.Session], namespace: str
) -> None:
    """The watchdog's latest-state reply can arrive after the stream has moved on; answering it
    would feed the filters the past and put an out-of-order reference in the recording."""
    server, client = session_pair
    answered: list[int] = []
    heard = threading.Event()

    def on_reference(sample: zenoh.Sample) -> None:
        answered.append(json.loads(sample.payload.to_bytes())["seq"])
        heard.set()

    client.declare_subscriber(controller.REFERENCE.key_in(namespace), on_reference)
    with Dynamics() as dynamics:
        core = ControllerCore(
            velkin_profile(),
            default_kinematics(),
            dynamics,
            LibraryKinematics(),
        )
        loop = ControlLoop(server, namespace, core, ControllerConfig(velkin_profile()))
        assert wait_for_subscribers([loop.reference_publisher], 5.0) == 1
        for seq, stamp_ns in ((5, 2_000), (3, 1_000), (6, 2_500), (0, 9_000)):
            loop.handle(state(seq, stamp_ns))
        deadline = time.monotonic() + 5.0
        while len(answered) < 3 and time.monotonic() < deadline:
            heard.wait(0.1)
        time.sleep(0.2)  # anything more would have come by now
    assert answered == [5, 6, 0], "3 is older than 5 in both seq and stamp; 0 is a new run"
