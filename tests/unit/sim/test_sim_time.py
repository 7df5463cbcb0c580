"""Commands and resets at simulation times, on the real simulator and controller core in this
process: a bounded lockstep run stands at its bound and moves on when told, a reset scheduled
ahead replaces the state at its period, a command with at_sim_time_s takes effect at the first
control update at or after it (its reply names it, each reference names the one in force), and a
reset leaves no trace of what came before it."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator

import pytest

from velkin.controller.handlers import ControllerHandlers
from velkin.robot.model import load_robot
from velkin.scenarios.local_loop import Loop, control_loop
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.sim.config import SimConfig
from velkin.sim.physics import Physics
from velkin.sim.simulator import Simulator
from velkin.transport.rpc import ServiceError

PERIOD_S = 0.001


class Answering:
    """A lockstep simulator whose every state is answered with a zero effort, as a controller
    would, from a queue (an answer inside `publish` would step the simulator reentrantly)."""

    def __init__(self, until_s: float | None) -> None:
        self.physics = Physics(load_robot())
        self.states: list[sim.JointState] = []
        self.queue: deque[sim.JointState] = deque()
        config = SimConfig(clock="lockstep", until_s=until_s, subscriber_wait_s=0)
        self.simulator = Simulator(self.physics, config, self._published)

    def _published(self, state: sim.JointState) -> None:
        self.states.append(state)
        self.queue.append(state)

    def answer(self) -> None:
        """Answer every state published, until the simulator publishes no more."""
        while self.queue:
            state = self.queue.popleft()
            self.simulator.on_effort(
                sim.EffortCommand(seq=state.seq, stamp_ns=0, effort=[0.0, 0.0, 9.81])
            )

    def start(self) -> None:
        self.simulator.publish(self.simulator.state)
        self.answer()


@pytest.fixture
def answering() -> Iterator[Answering]:
    running = Answering(until_s=0.005)
    yield running
    running.physics.close()


def test_a_bounded_lockstep_run_stands_at_its_bound_and_moves_on_when_told(
    answering: Answering,
) -> None:
    answering.start()
    assert [round(s.sim_time_s, 6) for s in answering.states] == [
        0.0,
        0.001,
        0.002,
        0.003,
        0.004,
        0.005,
    ]
    status = answering.simulator.status()
    assert status.standing
    assert status.until_s == pytest.approx(0.005)
    reply = answering.simulator.run_until(sim.RunRequest(until_s=0.0093))  # to 0.010
    answering.answer()
    assert reply.until_s == 0.0093
    assert answering.states[-1].sim_time_s == pytest.approx(0.010)
    assert answering.simulator.status().standing
    answering.simulator.run_until(sim.RunRequest(until_s=None))  # no bound: it runs on
    for _ in range(3):
        state = answering.queue.popleft()
        answering.simulator.on_effort(
            sim.EffortCommand(seq=state.seq, stamp_ns=0, effort=[0.0] * 3)
        )
    assert answering.states[-1].sim_time_s == pytest.approx(0.014)  # 0.011 on the call itself
    assert not answering.simulator.status().standing


def test_a_reset_scheduled_ahead_replaces_the_state_at_its_period(answering: Answering) -> None:
    answering.start()
    reply = answering.simulator.reset(
        sim.ResetRequest(q=[0.3, 0.2, 1.2], qdot=[0.0] * 3, at_sim_time_s=0.0072)
    )
    assert reply.state is None
    assert reply.at_sim_time_s == 0.0072
    answering.simulator.run_until(sim.RunRequest(until_s=0.01))
    answering.answer()
    at = {round(s.sim_time_s, 6): s for s in answering.states}
    assert at[0.007].epoch == 0
    assert at[0.008].epoch == 1  # the first boundary at or after 0.0072
    assert at[0.008].position == pytest.approx([0.3, 0.2, 1.2])
    assert len([s for s in answering.states if round(s.sim_time_s, 6) == 0.008]) == 1


def test_sim_run_is_refused_on_a_realtime_clock() -> None:
    with Physics(load_robot()) as physics:
        simulator = Simulator(physics, SimConfig(clock="realtime"), lambda _: None)
        with pytest.raises(ServiceError, match="lockstep"):
            simulator.run_until(sim.RunRequest(until_s=1.0))
    with pytest.raises(ValueError, match="lockstep"):
        SimConfig(clock="realtime", until_s=0.0)


def _first_with(loop: Loop, command_id: int) -> control.ControllerReference:
    return next(r for r in loop.references if r.command_id == command_id)


def test_a_command_at_a_simulation_time_takes_effect_at_the_first_update_at_or_after_it() -> None:
    with control_loop() as loop:
        handlers = ControllerHandlers(loop.core)
        loop.run(0.01)
        reply = handlers.joint_velocity(
            control.JointVelocityCommand(velocity=[0.2, 0.0, 0.0], at_sim_time_s=0.0505)
        )
        assert reply.command_id == 1
        assert reply.at_sim_time_s == 0.0505
        gains = handlers.gains(control.GainsRequest(kp=[70.0, 20.0, 10.0], at_sim_time_s=0.08))
        assert gains.command_id == 2
        assert gains.kp[0] == 70.0
        assert loop.core.gains.kp[0] != 70.0, "not in force before its time"
        loop.run(0.1)
        taken = _first_with(loop, 1)
        assert taken.sim_time_s == pytest.approx(0.051)
        assert taken.mode == "joint_velocity"
        before = [r for r in loop.references if r.sim_time_s < 0.051 - 1e-9]
        assert {r.command_id for r in before} == {0}
        assert {r.mode for r in before} == {"stop"}
        assert _first_with(loop, 2).sim_time_s == pytest.approx(0.08)
        assert loop.core.gains.kp[0] == 70.0
        status = handlers.status(control.StatusRequest())
        assert status.command_id == 2
        assert status.command_since_s == pytest.approx(0.08)
        assert status.pending_commands == 0


def test_a_command_without_a_time_takes_effect_at_the_next_update() -> None:
    with control_loop() as loop:
        handlers = ControllerHandlers(loop.core)
        loop.run(0.02)
        last = loop.references[-1].sim_time_s
        handlers.stop(control.StopRequest())
        assert handlers.status(control.StatusRequest()).pending_commands == 1
        loop.run(0.002)
        assert _first_with(loop, 1).sim_time_s == pytest.approx(last + PERIOD_S)


def _after_a_reset(
    history: tuple[float, float, float], seconds: float = 0.5
) -> list[sim.JointState]:
    """The states after a reset to the same place, from a run with another history before."""
    with control_loop() as loop:
        handlers = ControllerHandlers(loop.core)
        handlers.joint_velocity(control.JointVelocityCommand(velocity=list(history)))
        loop.run(seconds)
        handlers.stop(control.StopRequest())
        loop.simulator.reset(sim.ResetRequest(q=[0.2, 1.0, 1.1], qdot=[0.0, 0.0, 0.0]))
        after = len(loop.states)
        handlers.joint_velocity(control.JointVelocityCommand(velocity=[0.1, -0.1, 0.02]))
        loop.run(0.5)
        return loop.states[after - 1 :]


def test_nothing_before_a_reset_shapes_what_comes_after_it() -> None:
    """Filters, integrators, ramps and the effort the state reports start from defined values
    at a reset: two runs with different histories go on identically from the same reset (at the
    same simulation time: the drives' references are functions of it, rounded alike)."""
    first = _after_a_reset((0.3, -0.2, 0.05))
    second = _after_a_reset((-0.1, 0.4, -0.03))
    assert len(first) == len(second) > 400
    for a, b in zip(first, second, strict=True):
        assert (a.position, a.velocity, a.effort) == (b.position, b.velocity, b.effort)
