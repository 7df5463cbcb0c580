"""The pybullet simulator: torque control as the URDF says, its own brake, lockstep and resets."""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable

import pytest

from velkin.robot.rigid_body import RigidBody
from velkin.schemas.sim import EffortCommand, JointState, ResetRequest
from velkin.sim.config import SimConfig
from velkin.sim.physics import Physics
from velkin.sim.simulator import Simulator
from velkin.transport.rpc import ServiceError


def effort(seq: int, values: tuple[float, float, float]) -> EffortCommand:
    return EffortCommand(seq=seq, stamp_ns=0, effort=list(values))


def test_gravity_feed_forward_holds_joint3_and_zero_effort_lets_it_fall() -> None:
    with Physics() as physics, RigidBody() as dynamics:
        physics.reset([0.0, 1.0, 1.0], [0.0, 0.0, 0.0])
        gravity = dynamics.gravity([0.0, 1.0, 1.0])
        assert gravity[2] == pytest.approx(9.81, rel=1e-3), "link3's weight, from the URDF"
        for _ in range(1000):
            physics.apply_effort(dynamics.gravity(physics.state()[0].tolist()))
            physics.step()
        assert physics.state()[0][2] == pytest.approx(1.0, abs=1e-9)
        for _ in range(300):
            physics.apply_effort([0.0, 0.0, 0.0])
            physics.step()
        assert physics.state()[0][2] < 0.6, "with no effort joint 3 falls"


def test_only_the_urdf_joint_damping_takes_energy_out() -> None:
    """Kinetic energy falls as 0.7 N m s/rad on each joint says (no default link damping)."""
    with Physics() as physics, RigidBody() as dynamics:
        physics.reset([0.0, 0.5, 1.0], [1.0, 0.5, 0.0])

        def energy() -> float:
            q, qdot = physics.state()
            return float(0.5 * qdot @ dynamics.mass_matrix(q.tolist()) @ qdot)

        start, dissipated = energy(), 0.0
        for _ in range(200):
            q, qdot = physics.state()
            physics.apply_effort(dynamics.gravity(q.tolist()))
            physics.step()
            dissipated += 0.7 * float(qdot @ qdot) * physics.step_s
        assert start - energy() == pytest.approx(dissipated, rel=0.02)


def test_efforts_are_clipped_to_the_urdf_limits() -> None:
    with Physics() as physics:
        applied = physics.apply_effort([500.0, -500.0, 500.0])
        assert applied.tolist() == [100.0, -100.0, 50.0]


def test_the_brake_stops_the_joints_and_joint3_does_not_fall() -> None:
    with Physics() as physics:
        physics.reset([0.0, 1.0, 1.2], [1.0, -1.0, 0.0])
        physics.hold()
        for _ in range(2000):
            physics.step()
        q, qdot = physics.state()
        assert max(abs(v) for v in qdot) < 1e-6
        assert q[2] == pytest.approx(1.2, abs=1e-6)
        assert physics.applied[2] == pytest.approx(9.81, rel=1e-2)


def make_simulator(clock: str = "lockstep") -> tuple[Simulator, list[JointState], Physics]:
    physics = Physics()
    published: list[JointState] = []
    return Simulator(physics, SimConfig(clock=clock), published.append), published, physics  # type: ignore[arg-type]


def test_lockstep_runs_a_period_only_for_the_effort_of_the_current_state() -> None:
    simulator, published, physics = make_simulator()
    with physics:
        simulator.on_effort(effort(5, (0.0, 0.0, 9.81)))  # for a state not yet sent: refused
        assert simulator.seq == 0
        assert published == []
        simulator.on_effort(effort(0, (0.0, 0.0, 9.81)))
        assert simulator.seq == 1
        assert published[-1].seq == 1
        assert published[-1].sim_time_s == pytest.approx(0.001)
        assert published[-1].effort == pytest.approx([0.0, 0.0, 9.81])
        assert simulator.status().periods == 1
        assert simulator.status().effort_commands == 1
        assert simulator.status().efforts_rejected == 1


def test_lockstep_under_max_rtf_runs_no_faster_than_that_factor_of_real_time() -> None:
    """Commands as fast as they come, 300 periods of 1 ms at max_rtf 2: at least 0.15 s of wall
    time (a loaded machine only makes it longer)."""

    def wall_s(max_rtf: float) -> float:
        physics = Physics()
        published: list[JointState] = []
        config = SimConfig(clock="lockstep", max_rtf=max_rtf)
        simulator = Simulator(physics, config, published.append)
        with physics:
            simulator.on_effort(effort(0, (0.0, 0.0, 9.81)))  # pacing counts from the first
            started = time.monotonic()
            for _ in range(300):
                simulator.on_effort(effort(simulator.seq, (0.0, 0.0, 9.81)))
            return time.monotonic() - started

    assert wall_s(2.0) >= 0.145  # 0.150 less the first period, paced before `started`
    with pytest.raises(ValueError, match="max_rtf"):
        SimConfig(clock="lockstep", max_rtf=0.0)


def test_a_state_carries_no_denormals() -> None:
    """pybullet leaves values like -2.5e-323 in velocities at rest: they go out as 0."""
    simulator, _, physics = make_simulator()
    with physics:
        physics.reset([0.0, 1.5, 1.0], [-2.5e-323, 5e-324, 1e-310])
        state = simulator.reset(ResetRequest()).state
    assert state is not None
    assert state.velocity == [0.0, 0.0, 0.0]
    assert all(v == 0.0 or abs(v) >= 1e-300 for v in [*state.position, *state.effort])


def test_reset_teleports_and_refuses_positions_outside_the_limits() -> None:
    simulator, published, physics = make_simulator()
    with physics:
        reply = simulator.reset(ResetRequest(q=[0.5, -0.5, 2.0]))
        assert reply.state is not None
        assert reply.state.position == pytest.approx([0.5, -0.5, 2.0])
        assert published[-1] == reply.state
        with pytest.raises(ServiceError, match=r"joint3 = 2.5 is outside its limits"):
            simulator.reset(ResetRequest(q=[0.0, 0.0, 2.5]))
        assert simulator.state.position == pytest.approx([0.5, -0.5, 2.0])


def test_realtime_holds_the_arm_when_efforts_stop_and_releases_it_when_they_return() -> None:
    simulator, published, physics = make_simulator("realtime")
    stop = threading.Event()

    def until(condition: Callable[[], bool], *, feeding: bool, timeout_s: float = 5.0) -> bool:
        """Wait for condition (feeding efforts meanwhile, if asked); the machine may stall."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if feeding:
                simulator.on_effort(effort(simulator.seq, (0.0, 0.0, 9.81)))
            if condition():
                return True
            time.sleep(0.005)
        return False

    with physics:
        runner = threading.Thread(target=simulator.run, args=(stop,))
        runner.start()
        try:
            assert until(lambda: simulator.state.held, feeding=False), "no effort at all: held"
            height = simulator.state.position[2]
            assert until(lambda: not simulator.state.held, feeding=True), "efforts release it"
            assert until(lambda: simulator.state.held, feeding=False), "held again when they stop"
            assert simulator.holds == 1, "the hold before the first effort is not counted"
            assert simulator.state.position[2] == pytest.approx(height, abs=1e-3)
        finally:
            stop.set()
            runner.join()
    assert published[0].seq == 0
    assert all(b.seq == a.seq + 1 for a, b in itertools.pairwise(published))
