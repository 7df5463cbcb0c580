"""A stack over UDP (`velkin up --listen udp/...`): the streams, commands and queries all go
over it, and the arm is controlled as over TCP. What proves the link is UDP is the processes'
own sockets (Linux /proc): each has UDP sockets on loopback and no TCP socket at all, so
the states that moved the arm came over UDP; the motion is the simulator's measured state."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from stacks import start_configured_stack

from velkin.robot.kinematics import default_kinematics
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.stack.launch import free_loopback_port
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import open_session

K = default_kinematics()
#: A process's UDP sockets, those of them connected to one peer, its TCP sockets: (local, remote)
Sockets = tuple[list[tuple[str, str]], list[tuple[str, str]], list[tuple[str, str]]]


def test_a_lockstep_stack_over_udp_follows_joint_and_tool_commands(tmp_path: Path) -> None:
    port = free_loopback_port()
    config = UpConfig(listen=f"udp/127.0.0.1:{port}", clock="lockstep", log_dir=tmp_path)
    assert config.options.listen == ("udp/127.0.0.1:0",), "the peers speak udp among themselves"
    stack, _ = start_configured_stack(config)
    with stack, open_session(config.options) as session:
        ns = config.namespace
        call(
            session, ns, control.JOINT_VELOCITY, control.JointVelocityCommand(vq1=0.2, vq2=0, vq3=0)
        )
        state = after_sim_s(session, ns, 0.5)
        assert state.velocity[0] == pytest.approx(0.2, abs=3e-3)  # measured, by the simulator
        tool = control.EndEffectorVelocityCommand(vx=0.0, vy=0.1, vz=0.0)
        call(session, ns, control.END_EFFECTOR_VELOCITY, tool)
        start = after_sim_s(session, ns, 0.5)  # past the start's ramp
        end = after_sim_s(session, ns, 0.5)
        status = call(session, ns, control.STATUS, control.StatusRequest())
        # (this process's own sockets are left out: other tests' sessions share it)
        links = {child.name: sockets(child.process.pid) for child in stack.children}
    # the tool's measured travel over half a second of simulation, and its speed at the end
    travel = K.forward_position(end.position)[0] - K.forward_position(start.position)[0]
    measured = travel / (end.sim_time_s - start.sim_time_s)
    np.testing.assert_allclose(measured, [0.0, 0.1, 0.0], atol=1e-4)  # 0.1 mm/s of 100
    np.testing.assert_allclose(K.forward_velocity(end.position, end.velocity)[:3],
                               [0.0, 0.1, 0.0], atol=1e-4)  # fmt: skip
    assert status.loop.kinematics_failures == 0
    assert links["router"][0] == [(f"127.0.0.1:{port}", "0.0.0.0:0")], "it listens on udp"
    for name, (_, _, tcp) in links.items():
        assert tcp == [], f"{name} has TCP sockets: {tcp}"
    # the simulator and the controller, which exchange every state and drive command, have a
    # UDP link: one's connected socket sends to a UDP socket of the other's
    assert linked(links["sim"], links["controller"]) or linked(links["controller"], links["sim"])


def linked(a: Sockets, b: Sockets) -> bool:
    """Whether a connected UDP socket of `a` has a UDP socket of `b` at its other end."""
    return bool({remote for _, remote in a[1]} & {local for local, _ in b[0]})


def after_sim_s(session: zenoh.Session, namespace: str, seconds: float) -> sim.JointState:
    """The simulator's latest state once `seconds` of simulation time have passed."""
    latest = call(session, namespace, sim.LATEST_STATE, sim.LatestStateRequest())
    until, deadline = latest.sim_time_s + seconds, time.monotonic() + 60.0
    while latest.sim_time_s < until:
        assert time.monotonic() < deadline, "the simulation goes on"
        time.sleep(0.05)
        latest = call(session, namespace, sim.LATEST_STATE, sim.LatestStateRequest())
    return latest


def sockets(pid: int) -> Sockets:
    """A process's UDP sockets: all of them, and those connected to one peer; and its TCP
    sockets, in any state. Each as (local, remote) "ip:port", IPv4 and IPv6, from the process's
    file descriptors and /proc/PID/net."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue  # closed meanwhile
        if target.startswith("socket:["):
            inodes.add(target[len("socket:[") : -1])
    udp = [(a, b) for a, b, _ in _table(pid, "udp", inodes)]
    tcp = [(a, b) for a, b, _ in _table(pid, "tcp", inodes)]
    return udp, [(a, b) for a, b in udp if not b.endswith(":0")], tcp


def _table(pid: int, protocol: str, inodes: set[str]) -> list[tuple[str, str, str]]:
    """The rows of /proc/PID/net/PROTOCOL{,6} whose socket is one of `inodes`."""
    rows = []
    for table in (protocol, protocol + "6"):
        path = Path(f"/proc/{pid}/net/{table}")
        for line in path.read_text().splitlines()[1:] if path.exists() else []:
            words = line.split()
            if words[9] in inodes:
                rows.append((_address(words[1]), _address(words[2]), words[3]))
    return rows


def _address(hex_address: str) -> str:
    """/proc/net's "0100007F:1F90" as "127.0.0.1:8080" (IPv6 left in hex)."""
    host, port = hex_address.split(":")
    if len(host) == 8:
        host = ".".join(str(b) for b in bytes.fromhex(host)[::-1])
    return f"{host}:{int(port, 16)}"
