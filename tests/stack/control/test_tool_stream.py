"""NS/controller/tool on a real lockstep stack: each control update's tool pose and measured
twist, checked against rrbot's closed form (../shared/robot.md, written out here) at the joint
state of the same seq, and the tool command in force."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import zenoh

from velkin.controller.profiles import computed_torque_profile, sized_for
from velkin.controller.tool_stream import ToolStream
from velkin.robot.catalog import load_model
from velkin.robot.inverse_position import quaternion_matrix
from velkin.scenarios.collect import Collector
from velkin.scenarios.local_loop import control_loop
from velkin.scenarios.sim_clock import SimClock
from velkin.schemas import controller as control
from velkin.schemas.base import decode
from velkin.schemas.tool import TOOL, ToolState
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call


def closed_form(q: list[float], qdot: list[float]) -> tuple[list[float], list[float], float]:
    """rrbot's tool position, twist (vx, vy, vz, wx, wy, wz) and yaw."""
    q1, q2, q3 = q
    s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q1 + q2), math.cos(q1 + q2)
    jacobian = np.array(
        [[-(s12 + 0.9 * s1), -s12, 0], [c12 + 0.9 * c1, c12, 0], [0, 0, 1],
         [0, 0, 0], [0, 0, 0], [1, 1, 0]]
    )  # fmt: skip
    return [0.9 * c1 + c12, 0.9 * s1 + s12, q3], (jacobian @ qdot).tolist(), q1 + q2


def test_the_tool_stream_is_the_arms_tool_at_each_update(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    ns = lockstep_stack.namespace
    tools = stack_session.declare_subscriber(TOOL.key_in(ns), zenoh.handlers.FifoChannel(100_000))
    collector = Collector(stack_session, ns)
    clock = SimClock(stack_session, ns, collector)
    start = clock.stand()
    command = control.EndEffectorVelocityCommand(vx=0.0, vy=0.05, vz=0.0)
    taken = call(stack_session, ns, control.END_EFFECTOR_VELOCITY, command)
    clock.advance_to(start + 0.3)
    call(stack_session, ns, control.STOP, control.StopRequest())
    clock.release()
    time.sleep(0.2)
    collector.collect()
    received = []
    while (sample := tools.try_recv()) is not None:
        received.append(decode(sample.payload.to_bytes(), ToolState))
    states = {s.seq: s for s in collector.states}
    moving = [t for t in received if t.command_id == taken.command_id and t.seq in states]
    assert len(moving) > 250
    offsets: list[float] = []
    for tool in moving:
        state = states[tool.seq]
        position, twist, yaw = closed_form(state.position, state.velocity)
        assert tool.sim_time_s == state.sim_time_s
        assert tool.position == pytest.approx(position, abs=1e-12)
        assert tool.twist == pytest.approx(twist, abs=1e-12)
        rotation = quaternion_matrix(np.array(tool.orientation))
        assert abs(rotation[2, 2]) == pytest.approx(1.0)  # the tool's axis stays vertical
        offsets.append(math.remainder(math.atan2(rotation[1, 0], rotation[0, 0]) - yaw, math.tau))
        assert tool.commanded_twist == [0.0, 0.05, 0.0, 0.0, 0.0, 0.0]
        assert tool.commanded_axes == ["vx", "vy", "vz"]
    assert max(offsets) - min(offsets) < 1e-9  # its heading turns with q1 + q2, and only so
    assert np.mean([t.twist[1] for t in moving[-50:]]) == pytest.approx(0.05, abs=1e-4)


def test_a_tool_frame_command_is_streamed_in_the_base_frame_as_the_twist_is() -> None:
    """The panda under computed torque (the PID profiles take world-frame rows only), in
    this process: the commanded twist turned into the base frame, and the arm following it."""
    model = load_model("panda")
    with control_loop(sized_for(computed_torque_profile(), model), model=model) as loop:
        loop.run(0.1)
        loop.core.set_command(
            "end_effector_velocity", (0.05, 0.0, 0.0), None, axes=("vx", "vy", "vz"), frame="tool"
        )
        stream = ToolStream(loop.core)
        tools = []
        for _ in range(300):
            loop.run(0.001)
            tools.append(stream.at(loop.states[-1], loop.references[-1]))
    for tool in tools:
        rotation = quaternion_matrix(np.array(tool.orientation))
        assert tool.commanded_twist is not None
        assert tool.commanded_twist[:3] == pytest.approx(rotation @ [0.05, 0.0, 0.0], abs=1e-12)
    error = [np.subtract(t.twist[:3], t.commanded_twist[:3]) for t in tools[-50:]]  # type: ignore[index]
    assert np.abs(error).max() < 1e-3, "the arm follows the arrow it is drawn as"
