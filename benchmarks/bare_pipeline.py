"""The bare pipeline: velkin's lockstep message pattern with no computation, the baseline of
benchmarks/control_loop.py.

    python benchmarks/bare_pipeline.py sim|controller|kinematics --connect tcp/127.0.0.1:7447

- sim: publishes a joint state (a real JointState's JSON) on NS/sim/joint_states, and the next
  one each time a drive command arrives on NS/sim/drive;
- controller: on each state, publishes a drive command (a real DriveCommand's JSON). Like
  velkin's controller, it inverts its kinematics itself and asks no other process; its reference
  and tool streams go out only to observers, and there are none here;
- kinematics: up, with the inverse velocity queryable, but asked nothing (as in velkin's stack).
Each declares NS/alive/<role> when ready; the sim starts once the controller's token is up.
Each runs Zenoh's threads as velkin's process of its role does (velkin.cli.zenoh_pools).
"""

from __future__ import annotations

import argparse
import threading
import time
from typing import Any

import zenoh

from velkin.cli import zenoh_pools
from velkin.process import stop_event_on_signals
from velkin.schemas.base import alive_key, alive_pattern, encode
from velkin.schemas.sim import DriveCommand, JointState
from velkin.transport.session import add_zenoh_arguments, open_session, zenoh_options

JSON = zenoh.Encoding.APPLICATION_JSON
#: velkin's stream publishers' settings (velkin.transport.streams)
STREAM: dict[str, Any] = {
    "encoding": JSON,
    "express": True,
    "reliability": zenoh.Reliability.BEST_EFFORT,
    "congestion_control": zenoh.CongestionControl.DROP,
}
STATE = encode(
    JointState(
        seq=123456,
        stamp_ns=time.time_ns(),
        sim_time_s=123.456,
        name=["joint1", "joint2", "joint3"],
        position=[0.123456789, 1.23456789, 0.987654321],
        velocity=[0.0123456789, -0.123456789, 0.000123456],
        effort=[1.23456789, -2.3456789, 9.87654321],
    )
)
DRIVE = encode(
    DriveCommand(
        seq=123456,
        stamp_ns=time.time_ns(),
        q_ref=[0.123456789, 1.23456789, 0.987654321],
        qd_ref=[0.0123456789, -0.123456789, 0.000123456],
        tau_ff=[1.23456789, -2.3456789, 9.87654321],
        kp=[12.3456789, 23.456789, 98.7654321],
        kd=[60.0, 20.0, 40.0],
        valid_s=0.1,
    )
)
REPLY = b'{"qdot":[0.1234567,0.1234567,0.0],"condition_number":1.2345,"manipulability":0.5,' + (
    b'"damped":false,"damping":0.0,"method":"damped","q":[0.1,1.2,1.0]}'
)


def sim(session: zenoh.Session, ns: str, stop: threading.Event) -> list[object]:
    publisher = session.declare_publisher(f"{ns}/sim/joint_states", **STREAM)
    subscriber = session.declare_subscriber(f"{ns}/sim/drive", lambda _: publisher.put(STATE))
    while not stop.is_set():  # start once the controller listens
        if list(session.liveliness().get(alive_pattern(ns, "controller"), timeout=0.5)):
            break
    time.sleep(0.5)
    publisher.put(STATE)
    return [publisher, subscriber]


def controller(session: zenoh.Session, ns: str, _stop: threading.Event) -> list[object]:
    drive = session.declare_publisher(f"{ns}/sim/drive", **STREAM)
    states = session.declare_subscriber(
        f"{ns}/sim/joint_states", zenoh.handlers.FifoChannel(10_000)
    )

    def answer() -> None:
        while True:
            states.recv()
            drive.put(DRIVE)

    threading.Thread(target=answer, daemon=True).start()
    return [drive, states]


def kinematics(session: zenoh.Session, ns: str, _stop: threading.Event) -> list[object]:
    def reply(query: zenoh.Query) -> None:
        with query:
            query.reply(query.key_expr, REPLY, encoding=JSON)

    return [session.declare_queryable(f"{ns}/kinematics/inverse_velocity", reply)]


ROLES = {"sim": sim, "controller": controller, "kinematics": kinematics}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("role", choices=sorted(ROLES))
    add_zenoh_arguments(parser)
    args = parser.parse_args()
    zenoh_pools(args.role)  # Zenoh's threads as in velkin's process of the same role
    options = zenoh_options(args)
    stop = stop_event_on_signals()
    with open_session(options) as session:
        token = session.liveliness().declare_token(alive_key(options.namespace, args.role))
        kept = ROLES[args.role](session, options.namespace, stop)
        stop.wait()
        del kept, token


if __name__ == "__main__":
    main()
