"""A command is for the run of the arm it was given to. A simulator SIGKILLed mid Task 3 under
`velkin up` came back at t = 0 and was driven on at once at vy = 0.2 m/s by the command in force
(no timeout), with nobody commanding; a reset, which teleports the arm, kept it going too. Now a
new simulator session, or a reset, stops the controller until it is commanded again."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import zenoh
from stacks import alive, background_up, cmdline, session_of, tool_speed

from velkin.controller.command import RunWatch
from velkin.scenarios.collect import Collector
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import wait_for_services

START = [0.0, 1.5707963267948966, 1.0]
TASK3 = control.EndEffectorVelocityCommand(vx=0.0, vy=0.2, vz=0.0)  # no timeout


def latest(session: zenoh.Session, ns: str) -> sim.JointState:
    """The simulator's latest state. Its stack runs lockstep as fast as it can: on a loaded
    machine (two test workers) a query waited over 2 s for the racing simulator's reply."""
    return call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest(), timeout_s=10.0)


def run_for(session: zenoh.Session, ns: str, seconds: float) -> sim.JointState:
    """Let `seconds` of simulation time pass (asked of the simulator); its latest state."""
    state = latest(session, ns)
    until, deadline = state.sim_time_s + seconds, time.monotonic() + 60
    while state.sim_time_s < until:
        assert time.monotonic() < deadline, "the simulation goes on"
        time.sleep(0.05)
        state = latest(session, ns)
    return state


def test_a_simulator_restarted_under_up_mid_task3_is_not_driven_by_the_old_command(
    tmp_path: Path,
) -> None:
    with background_up(tmp_path, "--log-dir", str(tmp_path)) as up:
        ns = "rrbot"
        with open_session(ZenohOptions(namespace=ns, connect=(up.endpoint,))) as session:
            wait_for_services(session, ns, ["sim", "kinematics", "controller"], timeout_s=30)
            call(session, ns, control.STOP, control.StopRequest())
            call(session, ns, sim.RESET, sim.ResetRequest(q=START, qdot=[0.0] * 3))
            call(session, ns, control.END_EFFECTOR_VELOCITY, TASK3)
            moving = run_for(session, ns, 0.5)
            assert abs(tool_speed(moving) - 0.2) < 1e-3, "Task 3 under way"
            old_sim = session_of(session, ns, "sim")
            (pid,) = [p for p in up.children() if "sim" in cmdline(p)[2:4]]
            collector = Collector(session, ns)
            os.kill(pid, signal.SIGKILL)
            deadline = time.monotonic() + 60
            while alive(pid) or session_of(session, ns, "sim") == old_sim:
                assert time.monotonic() < deadline, "up starts a new simulator"
                time.sleep(0.1)
            run_for(session, ns, 1.0)
            status = call(session, ns, control.STATUS, control.StatusRequest())
            collector.collect()
            # the new run's states: after the old one's, if any came after the collector did
            states = collector.states
            starts = [
                i for i in range(1, len(states)) if states[i].sim_time_s < states[i - 1].sim_time_s
            ]
            new_run = states[starts[-1] :] if starts else states
            speeds = [tool_speed(s) for s in new_run]
            print(
                f"\nnew simulator: {len(new_run)} states, tool at most {max(speeds):.2e} m/s; "
                f"controller {status.mode}: {status.halted_because}"
            )
            assert new_run, "the new simulator's states were collected"
            assert new_run[0].sim_time_s < 0.1, "a new run from t = 0"
            assert status.mode == "stop"
            assert "a new simulator session" in str(status.halted_because)
            assert "stopped until commanded again" in str(status.halted_because)
            assert max(speeds) < 1e-3, "the arm does not move"
            call(session, ns, control.END_EFFECTOR_VELOCITY, TASK3)
            moving = run_for(session, ns, 0.5)
            assert abs(tool_speed(moving) - 0.2) < 1e-3, "and moves again once commanded"


def test_a_reset_stops_the_command_it_came_after(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    """The same simulator, reset: the arm is elsewhere, the command was for where it was."""
    ns = lockstep_stack.namespace
    call(
        stack_session,
        ns,
        control.JOINT_VELOCITY,
        control.JointVelocityCommand(velocity=[0.3, 0.0, 0.0]),
    )
    assert abs(run_for(stack_session, ns, 0.5).velocity[0] - 0.3) < 1e-3
    call(stack_session, ns, sim.RESET, sim.ResetRequest(q=[0.5, 1.2, 1.0], qdot=[0.0] * 3))
    after = run_for(stack_session, ns, 0.5)
    status = call(stack_session, ns, control.STATUS, control.StatusRequest())
    assert status.mode == "stop"
    assert "a reset of the arm" in str(status.halted_because)
    assert np.abs(after.velocity).max() < 1e-3
    assert np.allclose(after.position, [0.5, 1.2, 1.0], atol=1e-3), "held where the reset put it"
    call(
        stack_session,
        ns,
        control.JOINT_VELOCITY,
        control.JointVelocityCommand(velocity=[0.3, 0.0, 0.0]),
    )
    assert abs(run_for(stack_session, ns, 0.5).velocity[0] - 0.3) < 1e-3, "commanded again"
    call(stack_session, ns, control.STOP, control.StopRequest())


def test_only_a_newer_epoch_or_a_new_session_begins_a_new_run() -> None:
    """A reset counts the epoch up: a state of an older epoch (a forgery on the stream) begins
    no run, nor does the real stream going on after it; a newer one, or a new session, does."""

    def state(epoch: int) -> sim.JointState:
        return sim.JointState(seq=1, stamp_ns=1, sim_time_s=0.0, position=[0.0], velocity=[0.0],
                              effort=[0.0], epoch=epoch)  # fmt: skip

    watch = RunWatch()
    watch.from_simulator("a")
    assert watch.new_run(state(3), None) is None, "the first state: nothing to stop"
    assert watch.new_run(state(0), state(3)) is None, "a forged older epoch"
    assert watch.new_run(state(3), state(0)) is None, "the real stream going on after it"
    assert (why := watch.new_run(state(4), state(3))) is not None
    assert why.startswith("a reset of the arm")
    watch.from_simulator("b")
    assert (why := watch.new_run(state(0), state(4))) is not None
    assert why.startswith("a new simulator session")
    assert watch.new_run(state(0), state(0)) is None, "the new session's epochs count afresh"
