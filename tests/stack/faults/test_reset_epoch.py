"""A reset is unambiguous in the stream: the states from it on carry a new epoch, and the scenario
measures from it alone (it measured 700 mm of joint-3 deviation after a joint-position command,
keeping the state before the reset, which shares the reset's sim_time_s)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from stacks import start_up_stack

from velkin.scenarios.task3_figures import ScenarioConfig
from velkin.scenarios.task3_scenario import run_task3
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.sim import Clock
from velkin.transport.rpc import call
from velkin.transport.session import ZenohOptions, open_session


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_task3_after_a_joint_position_command_measures_from_the_reset(
    tmp_path: Path, clock: Clock
) -> None:
    """On the realtime clock the drive command in force at the reset (its reference where joint
    3 was, at 1.7 m) went on pulling the arm until the controller answered the reset's state:
    1.6 to 3.3 mm of joint-3 deviation. The simulator now holds a reset arm where it was put
    until a command answers a state of its epoch."""
    stack, up = start_up_stack(tmp_path, clock=clock)
    options = ZenohOptions(namespace=up.namespace, connect=up.options.connect)
    with stack, open_session(options) as session:
        ns = up.namespace
        call(
            session,
            ns,
            control.JOINT_POSITION,
            control.JointPositionCommand(q1=0.5, q2=1.0, q3=1.7),
        )
        before = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
        deadline = time.monotonic() + 60
        while before.sim_time_s < 1.0 or abs(before.position[2] - 1.7) > 0.01:
            assert time.monotonic() < deadline, "joint 3 goes to 1.7"
            time.sleep(0.1)
            before = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
        figures = run_task3(session, ns, ScenarioConfig())
        after = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
    assert after.epoch == before.epoch + 1, "the scenario's reset began a new epoch"
    print(f"\n{clock}: joint 3 strayed {figures.joint3_max_deviation_mm:.4f} mm")
    assert figures.joint3_max_deviation_mm <= 0.01, "measured from the reset, and held there"
    assert figures.rms_error_y_mm_s <= 1.0


def test_the_viewer_s_tool_path_starts_anew_at_a_reset(tmp_path: Path) -> None:
    """The path is of the tool's motion: no line from where the tool was to where the reset put
    it. Real states of the real simulator, logged by the viewer's logger to an .rrd read back."""
    import numpy as np
    import rerun as rr
    from rrd import column, entity_batches

    from velkin.robot.model import load_robot
    from velkin.scenarios.local_loop import control_loop
    from velkin.viewing.rerun_log import RerunLogger

    with control_loop() as loop:
        loop.core.set_command("joint_velocity", (0.5, -0.5, 0.0), None)
        loop.run(1.0)
        before = len(loop.states)
        loop.simulator.reset(sim.ResetRequest(q=[0.3, 0.2, 1.2]))
        loop.run(0.5)
        states = loop.states
    assert {s.epoch for s in states[before:]} == {states[-1].epoch} != {states[0].epoch}
    rrd = tmp_path / "reset.rrd"
    recording = rr.RecordingStream("velkin")
    recording.save(str(rrd))
    logger = RerunLogger(recording, load_robot())
    logger.log_static()
    logger.log_states(states[: before + 10])  # a batch across the reset
    logger.log_states(states[before + 10 :])
    recording.flush()
    recording.disconnect()
    strips = column(entity_batches(rrd)["/world/tool_path"], "LineStrips3D:strips")
    last = np.array(strips[-1][0])
    after = logger.arm.tool_positions(np.array([s.position for s in states[before:]]))
    distances = np.linalg.norm(last[:, None, :] - after[None, :, :], axis=2).min(axis=1)
    assert distances.max() < 1e-6, "every point of the path is of the tool after the reset"
    assert len(last) >= 40
