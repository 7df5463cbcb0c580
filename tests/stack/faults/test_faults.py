"""Processes die; the arm stays safe, and the stack picks up again. Each test says in numbers what
it proves (printed with -s): hold drift in mm, reaction time in ms, effort jumps in N m or N."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from stacks import start_up_stack, tool_speed

from velkin.robot.kinematics import default_kinematics
from velkin.scenarios.collect import Collector
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.stack.launch import Stack
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import open_session
from velkin.transport.streams import wait_for_services

K = default_kinematics()


def kill(stack: Stack, name: str) -> None:
    """SIGKILL one of the stack's processes (only one we started, by its pid)."""
    found = next(c for c in stack.children if c.name == name)
    found.process.send_signal(signal.SIGKILL)
    found.process.wait(timeout=10)
    stack.children.remove(found)


def wait_sim_time(collector: Collector, seconds: float, *, timeout_s: float = 60.0) -> None:
    """Let `seconds` of simulation time pass (from the latest state this collector has)."""
    collector.wait_for(lambda: bool(collector.states), timeout_s=timeout_s)
    target = collector.sim_time_s + seconds
    collector.wait_for(lambda: collector.sim_time_s >= target, timeout_s=timeout_s)


def start_moving(
    session: zenoh.Session,
    up: UpConfig,
    collector: Collector,
    vy: float,
    *,
    tolerance: float = 1e-3,
) -> None:
    """From rest at the usual start, the tool moving at vy (realtime tracks less tightly on a
    loaded machine: the loop skips to the newest state when it falls behind)."""
    ns = up.namespace
    call(session, ns, control.STOP, control.StopRequest())
    call(session, ns, sim.RESET, sim.ResetRequest(q=[0.0, 1.5707963267948966, 1.0], qdot=[0.0] * 3))
    call(
        session,
        ns,
        control.END_EFFECTOR_VELOCITY,
        control.EndEffectorVelocityCommand(vx=0.0, vy=vy, vz=0.0),
    )
    wait_sim_time(collector, 0.6)
    assert abs(tool_speed(collector.states[-1]) - abs(vy)) < tolerance, (
        "moving at the commanded speed"
    )


@pytest.mark.serial  # a realtime stack: it runs alone, after the parallel tests
def test_a_killed_controller_leaves_the_arm_held_and_a_new_one_takes_over(tmp_path: Path) -> None:
    stack, up = start_up_stack(tmp_path, clock="realtime")
    with stack, open_session(up.options) as session:
        collector = Collector(session, up.namespace, efforts=True)
        start_moving(session, up, collector, 0.2, tolerance=0.03)
        kill(stack, "controller")
        collector.wait_for(
            lambda: bool(collector.states) and collector.states[-1].held, timeout_s=10
        )
        wait_sim_time(collector, 1.0)
        last_effort = collector.efforts[-1]
        answered = next(s for s in collector.states if s.seq == last_effort.seq)
        first_held = next(s for s in collector.states if s.held and s.seq > last_effort.seq)
        reaction_ms = 1e3 * (first_held.stamp_ns - last_effort.stamp_ns) * 1e-9  # wall clock
        # In simulation time: what the simulator's own schedule did, whatever the machine's
        # stalls (this machine's VM is paused for 100 ms and more now and then).
        reaction_sim_ms = 1e3 * (first_held.sim_time_s - answered.sim_time_s)
        held = [s for s in collector.states if s.seq >= first_held.seq]
        drift_mm = 1e3 * np.linalg.norm(
            K.forward_position(held[-1].position)[0] - K.forward_position(answered.position)[0]
        )
        q3_drop_mm = 1e3 * (held[0].position[2] - min(s.position[2] for s in held))
        print(
            f"\nheld {reaction_sim_ms:.0f} ms of simulation ({reaction_ms:.0f} ms of wall clock) "
            f"after the last effort; the tool coasted {drift_mm:.1f} mm "
            f"(it was at 0.2 m/s); joint 3 dropped {q3_drop_mm:.4f} mm while held"
        )
        assert reaction_sim_ms <= 100.0 + 10.0, "the 100 ms watchdog, plus a few periods"
        assert max(abs(v) for v in held[-1].velocity[:2]) < 1e-3, "joints 1 and 2 at rest"
        assert q3_drop_mm < 0.1, "joint 3 does not fall"
        assert drift_mm < 0.2 * (reaction_sim_ms + 50), "no further than the reaction allows (mm)"

        holding_effort = np.array(held[-1].effort)
        stack.start("controller", "controller")
        wait_for_services(session, up.namespace, ["controller"], timeout_s=30)
        collector.wait_for(lambda: not collector.states[-1].held, timeout_s=10)
        # what the new controller's first command applied (over the period after its state)
        first_new = next(s for s in collector.states if s.seq > held[-1].seq and not s.held)
        jump = np.abs(np.array(first_new.effort) - holding_effort)
        print(
            "the new controller's first effort differs from the brake's by "
            f"{jump.round(4).tolist()}"
        )
        assert jump.max() < 0.5, "it picks up the held state with no effort jump"
        call(
            session,
            up.namespace,
            control.END_EFFECTOR_VELOCITY,
            control.EndEffectorVelocityCommand(vx=0.0, vy=-0.1, vz=0.0),
        )
        wait_sim_time(collector, 0.8)
        velocity = K.forward_velocity(collector.states[-1].position, collector.states[-1].velocity)[
            :3
        ]
        assert np.allclose(velocity, [0.0, -0.1, 0.0], atol=0.03), "and obeys new commands"


def test_without_the_simulator_the_controller_reports_stale_sends_nothing_and_resumes(
    tmp_path: Path,
) -> None:
    stack, up = start_up_stack(tmp_path)
    ns = up.namespace
    with stack, open_session(up.options) as session:
        collector = Collector(session, ns, efforts=True)
        start_moving(session, up, collector, 0.05)
        kill(stack, "sim")
        deadline = time.monotonic() + 10
        while call(session, ns, control.STATUS, control.StatusRequest()).state_fresh:
            assert time.monotonic() < deadline, "the controller sees its state go stale"
            time.sleep(0.05)
        collector.collect()
        efforts_while_gone, states_while_gone = len(collector.efforts), len(collector.states)
        time.sleep(1.0)
        collector.collect()
        assert len(collector.efforts) == efforts_while_gone, (
            "no effort goes out with no state to answer"
        )
        stack.start("sim", "sim", "--clock", "lockstep")
        wait_for_services(session, ns, ["sim"], timeout_s=30)
        collector.wait_for(
            lambda: collector.states[-1].seq > 100, timeout_s=30
        )  # a new run from seq 0
        restarted = [s for s in collector.states if s.sim_time_s < 0.2 and s.seq < 200]
        answers = [e for e in collector.efforts[efforts_while_gone:] if e.seq <= 3]
        assert answers, "the new simulator's first states were answered"
        new_run = collector.states[states_while_gone:]
        applied = [s.effort for s in new_run if 1 <= s.seq <= 4]  # what those answers gave
        print(f"\nafter the restart the first efforts are {applied[:2]}")
        assert applied, "the new run's first states were collected"
        assert all(abs(e[2] - 9.81) < 0.5 for e in applied), "gravity, no jump"
        status = call(session, ns, control.STATUS, control.StatusRequest())
        assert status.state_fresh is True
        # the command was for the old simulator's arm: stopped until commanded again
        assert status.mode == "stop", status.halted_because
        call(
            session,
            ns,
            control.END_EFFECTOR_VELOCITY,
            control.EndEffectorVelocityCommand(vx=0.0, vy=0.05, vz=0.0),
        )
        wait_sim_time(collector, 0.8)
        assert abs(tool_speed(collector.states[-1]) - 0.05) < 1e-3, "and a new command goes on"
        assert restarted, "the states came from the new simulator"


def test_a_killed_kinematics_service_leaves_the_tool_mode_running(tmp_path: Path) -> None:
    """The controller inverts the kinematics in its own process: no period waits on the
    kinematics service, so its death costs the arm nothing."""
    stack, up = start_up_stack(tmp_path)
    ns = up.namespace
    with stack, open_session(up.options) as session:
        collector = Collector(session, ns)
        start_moving(session, up, collector, 0.05)
        kill(stack, "kinematics")
        wait_sim_time(collector, 1.0)
        status = call(session, ns, control.STATUS, control.StatusRequest())
        print(
            f"\nwithout the kinematics service: mode {status.mode}, "
            f"halted {status.halted_because}; tool speed {tool_speed(collector.states[-1]):.4f} m/s"
        )
        assert status.mode == "end_effector_velocity"
        assert status.halted_because is None
        assert status.loop.kinematics_failures == 0
        assert abs(tool_speed(collector.states[-1]) - 0.05) < 1e-3, "on at the commanded speed"


def test_a_killed_recorder_does_not_disturb_the_loop(tmp_path: Path) -> None:
    stack, up = start_up_stack(tmp_path)
    ns = up.namespace
    stack.start("recorder", "record", "--output", str(tmp_path / "killed.mcap"))
    with stack, open_session(up.options) as session:
        wait_for_services(session, ns, ["recorder"], timeout_s=30)
        collector = Collector(session, ns)
        start_moving(session, up, collector, 0.05)
        before = collector.states[-1].seq
        kill(stack, "recorder")
        wait_sim_time(collector, 1.0)
        seqs = [s.seq for s in collector.states if s.seq >= before]
        assert seqs == list(range(before, before + len(seqs))), "no gap in the loop's states"
        assert abs(tool_speed(collector.states[-1]) - 0.05) < 1e-3
