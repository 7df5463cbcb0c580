"""A stack over UDP (`velkin up --listen udp/...`): the streams, commands and queries all go
over it, and the arm is controlled as over TCP."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import zenoh
from stacks import start_configured_stack

from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.stack.launch import free_loopback_port
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import open_session


def test_a_lockstep_stack_over_udp_follows_joint_and_tool_commands(tmp_path: Path) -> None:
    config = UpConfig(
        listen=f"udp/127.0.0.1:{free_loopback_port()}", clock="lockstep", log_dir=tmp_path
    )
    assert config.options.listen == ("udp/127.0.0.1:0",), "the peers speak udp among themselves"
    stack, _ = start_configured_stack(config)
    with stack, open_session(config.options) as session:
        ns = config.namespace
        call(
            session, ns, control.JOINT_VELOCITY, control.JointVelocityCommand(vq1=0.2, vq2=0, vq3=0)
        )
        state = after_sim_s(session, ns, 0.5)
        assert state.velocity[0] == pytest.approx(0.2, abs=3e-3)
        tool = control.EndEffectorVelocityCommand(vx=0.0, vy=0.1, vz=0.0)
        call(session, ns, control.END_EFFECTOR_VELOCITY, tool)
        after_sim_s(session, ns, 0.5)
        status = call(session, ns, control.STATUS, control.StatusRequest())
    assert status.kinematics_available
    assert status.loop.kinematics_failures == 0
    assert status.reference_end_effector_velocity is not None
    assert status.reference_end_effector_velocity[1] == pytest.approx(0.1, abs=1e-3)


def after_sim_s(session: zenoh.Session, namespace: str, seconds: float) -> sim.JointState:
    """The simulator's latest state once `seconds` of simulation time have passed."""
    latest = call(session, namespace, sim.LATEST_STATE, sim.LatestStateRequest())
    until, deadline = latest.sim_time_s + seconds, time.monotonic() + 60.0
    while latest.sim_time_s < until:
        assert time.monotonic() < deadline, "the simulation goes on"
        time.sleep(0.05)
        latest = call(session, namespace, sim.LATEST_STATE, sim.LatestStateRequest())
    return latest
