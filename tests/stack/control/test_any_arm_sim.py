"""The simulator on real arms' URDFs (panda, iiwa, xarm6 from pybullet_data): gravity as the
model says, the locked joints held, N-joint messages checked, `velkin sim --robot` as a process."""

from __future__ import annotations

import re
import shutil
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import msgspec
import numpy as np
import pybullet
import pybullet_data
import pytest
import zenoh

from velkin.robot.model import parse_urdf, urdf_path
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import RobotChoice
from velkin.schemas import sim
from velkin.schemas.base import alive_key, encode
from velkin.sim.config import SimConfig
from velkin.sim.physics import UNLIMITED_HOLD_FORCE, Physics
from velkin.sim.simulator import Simulator
from velkin.stack.launch import Stack, free_loopback_port, velkin_command
from velkin.transport.rpc import ServiceError, call
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import declare_stream_publisher, session_id

ARMS = ("panda", "iiwa", "xarm6")
ONE_SECOND = 1000  # physics steps of 1 ms


def settle(physics: Physics, dynamics: RigidBody | None, steps: int) -> float:
    """Run `steps` under gravity compensation (or zero effort, without dynamics); the largest
    distance from where the chain started (rad or m)."""
    start = physics.state()[0]
    for _ in range(steps):
        q = physics.state()[0]
        physics.apply_effort(np.zeros(q.size) if dynamics is None else dynamics.gravity(q.tolist()))
        physics.step()
    return float(np.abs(physics.state()[0] - start).max())


@pytest.mark.parametrize("robot", ARMS)
def test_gravity_compensation_holds_each_arm_at_home_and_zero_effort_lets_it_fall(
    robot: str,
) -> None:
    choice = RobotChoice(robot)
    model, home = choice.model(), choice.home()
    with Physics(model) as physics, RigidBody(model) as dynamics:
        physics.reset(home, [0.0] * len(home))
        assert settle(physics, dynamics, ONE_SECOND) < 1e-4, "the model's gravity holds it"
        physics.reset(home, [0.0] * len(home))
        assert settle(physics, None, ONE_SECOND) > 0.05, "with no effort the arm falls"


@pytest.mark.parametrize("robot", ARMS)
def test_the_brake_stops_every_chain_joint_and_holds_it_against_gravity(robot: str) -> None:
    choice = RobotChoice(robot)
    model, home = choice.model(), np.array(choice.home())
    with Physics(model) as physics:
        physics.reset(home, [0.5] * home.size)
        physics.hold()
        physics.step(ONE_SECOND)
        at = physics.state()[0]
        physics.step(ONE_SECOND)
        q, qdot = physics.state()
        assert np.abs(at - home).max() < 0.02, "braked within a few hundredths of a rad"
        assert np.abs(qdot).max() < 1e-6
        assert np.abs(q - at).max() < 1e-6, "no creep under gravity"


def test_the_pandas_locked_fingers_stay_put_while_the_arm_swings() -> None:
    choice = RobotChoice("panda")
    model, home = choice.model(), choice.home()
    with Physics(model) as physics, RigidBody(model) as dynamics:
        assert [j.name for j in model.locked] == ["panda_finger_joint1", "panda_finger_joint2"]
        physics.reset(home, [0.0] * 7)
        drift, swing = 0.0, np.array([30.0, 30.0, 30.0, 30.0, 5.0, 5.0, 5.0])
        for step in range(2 * ONE_SECOND):
            q = physics.state()[0]
            physics.apply_effort(np.array(dynamics.gravity(q.tolist())) + swing * np.sin(step / 50))
            physics.step()
            drift = max(drift, float(np.abs(physics.locked_state() - 0.0).max()))
        assert float(np.abs(physics.state()[0] - home).max()) > 0.5, "the arm did move"
        assert drift < 1e-5


def test_a_urdf_without_effort_limits_takes_any_effort_and_is_held_with_a_finite_force() -> None:
    text = re.sub(r'\seffort="[^"]*"', "", urdf_path().read_text())
    model = parse_urdf(text, source=urdf_path())
    assert model.effort_limits == (np.inf, np.inf, np.inf)
    with Physics(model) as physics:
        assert physics.apply_effort([500.0, -500.0, 5e4]).tolist() == [500.0, -500.0, 5e4]
        assert physics.hold_forces == [UNLIMITED_HOLD_FORCE] * 3
        physics.reset([0.0, 1.0, 1.2], [1.0, -1.0, 0.0])
        physics.hold()
        physics.step(2000)
        q, qdot = physics.state()
        assert np.abs(qdot).max() < 1e-6
        assert q[2] == pytest.approx(1.2, abs=1e-6), "joint 3 does not fall"


@pytest.fixture
def panda_simulator() -> Iterator[tuple[Simulator, list[sim.JointState]]]:
    choice = RobotChoice("panda")
    published: list[sim.JointState] = []
    with Physics(choice.model()) as physics:
        config = SimConfig(clock="lockstep", initial_q=choice.home())
        yield Simulator(physics, config, published.append), published


def test_the_joint_states_name_the_chain_joints(
    panda_simulator: tuple[Simulator, list[sim.JointState]],
) -> None:
    simulator, published = panda_simulator
    model = simulator.physics.model
    assert simulator.state.name == model.joint_names
    assert simulator.state.position == pytest.approx(RobotChoice("panda").home())
    assert simulator.state.velocity == [0.0] * 7
    with RigidBody(model) as dynamics:
        gravity = dynamics.gravity(simulator.state.position)
    simulator.on_effort(sim.EffortCommand(seq=0, stamp_ns=0, effort=list(gravity)))
    assert published[-1].seq == 1
    assert published[-1].name == model.joint_names
    assert len(published[-1].effort) == 7


@pytest.mark.parametrize("field", ["q", "qdot"])
def test_a_reset_of_the_wrong_length_is_an_error_naming_the_joints(
    panda_simulator: tuple[Simulator, list[sim.JointState]], field: str
) -> None:
    simulator, _ = panda_simulator
    before = simulator.state
    with pytest.raises(ServiceError, match=rf"{field} has 3 entries, but panda takes 7") as error:
        simulator.reset(msgspec.convert({field: [0.0, 0.0, 0.0]}, sim.ResetRequest))
    assert "panda_joint1, panda_joint2" in str(error.value)
    assert simulator.state == before


def test_an_effort_of_the_wrong_length_is_refused_and_counted(
    panda_simulator: tuple[Simulator, list[sim.JointState]],
) -> None:
    simulator, published = panda_simulator
    simulator.on_effort(sim.EffortCommand(seq=0, stamp_ns=0, effort=[0.0] * 3))
    simulator.on_effort(
        sim.EffortCommand(seq=0, stamp_ns=0, effort=[0.0] * 7, static_effort=[0.0] * 6)
    )
    assert (simulator.seq, published) == (0, [])
    assert simulator.status().efforts_rejected == 2
    simulator.on_effort(sim.EffortCommand(seq=0, stamp_ns=0, effort=[0.0] * 7))
    assert simulator.seq == 1, "the next good effort runs the period"


def test_an_initial_q_of_the_wrong_length_stops_the_simulator_naming_the_joints() -> None:
    with (
        Physics(RobotChoice("panda").model()) as physics,
        pytest.raises(ValueError, match=r"initial_q has 3 entries.*panda_joint7"),
    ):
        Simulator(physics, SimConfig(), lambda _: None)  # rrbot's start


@contextmanager
def sim_process(tmp_path: Path, namespace: str, *flags: str) -> Iterator[zenoh.Session]:
    """A router and `velkin sim FLAGS` (lockstep) as real processes, and a session on them;
    both processes stopped however the test ends."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace=namespace, connect=(endpoint,))
    with Stack(options, log_dir=tmp_path / "logs") as stack:
        stack.start_router(endpoint)
        stack.start("sim", "sim", "--clock", "lockstep", "--subscriber-wait-s", "0", *flags)
        with open_session(options) as session:
            stack.wait_ready(session, ["sim"], timeout_s=60)
            yield session


def as_controller(session: zenoh.Session, namespace: str) -> zenoh.LivelinessToken:
    """Make `session` the live controller, whose efforts the simulator takes."""
    return session.liveliness().declare_token(
        alive_key(namespace, "controller", session_id(session))
    )


def until(condition: Callable[[], bool], act: Callable[[], None], timeout_s: float = 20.0) -> None:
    """Act until the condition holds (samples sent before the routes are known go nowhere)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        act()
        time.sleep(0.05)


def test_a_panda_sim_process_describes_its_robot_and_refuses_short_efforts(tmp_path: Path) -> None:
    model, ns = RobotChoice("panda").model(), "anyarm"
    with sim_process(tmp_path, ns, "--robot", "panda") as session:
        robot = call(session, ns, sim.ROBOT, sim.RobotRequest())
        assert robot.urdf_sha256 == model.urdf_sha256
        assert [j.name for j in robot.joints] == model.joint_names
        assert (len(robot.joints), len(robot.locked)) == (7, 2)
        assert (robot.base_link, robot.tool_link) == ("panda_link0", "panda_hand")
        state = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
        assert state.name == model.joint_names
        _token = as_controller(session, ns)  # kept until the session closes
        publisher = declare_stream_publisher(session, sim.EFFORT.key_in(ns))

        def send(seq: int, entries: int) -> None:
            publisher.put(encode(sim.EffortCommand(seq=seq, stamp_ns=0, effort=[0.0] * entries)))

        def status() -> sim.SimStatus:
            return call(session, ns, sim.STATUS, sim.SimStatusRequest())

        until(lambda: status().seq == 1, lambda: send(0, 7))  # the controller is known
        rejected = status().efforts_rejected
        send(1, 3)
        until(lambda: status().efforts_rejected == rejected + 1, lambda: None)
        assert status().seq == 1, "a short effort runs no period"
        until(lambda: status().seq == 2, lambda: send(1, 7))
    log_text = (tmp_path / "logs" / "sim.log").read_text()
    assert "robot panda: 7 joints (panda_joint1" in log_text
    assert "base panda_link0, tool panda_hand, locked: panda_finger_joint1 at 0" in log_text


def package_urdf(tmp_path: Path) -> tuple[Path, Path]:
    """pybullet_data's xarm6 URDF in a folder of its own with package://xarm_description meshes,
    and a package folder (copied meshes) that holds xarm_description: (URDF, package folder)."""
    source = Path(pybullet_data.getDataPath()) / "xarm"
    packages = tmp_path / "packages"
    shutil.copytree(source / "xarm_description", packages / "xarm_description")
    text, count = re.subn(
        r'filename="(?:package://xarm_description/)?(meshes/[^"]+)"',
        r'filename="package://xarm_description/\1"',
        (source / "xarm6_robot.urdf").read_text(),
    )
    assert count == 14
    urdf = tmp_path / "robot" / "xarm6.urdf"
    urdf.parent.mkdir()
    urdf.write_text(text)
    return urdf, packages


def test_a_urdf_with_package_meshes_loads_them_through_the_package_path(tmp_path: Path) -> None:
    urdf, packages = package_urdf(tmp_path)
    choice = RobotChoice(str(urdf), package_path=str(packages))
    with Physics(choice.model(), choice.package_path) as physics:
        shapes = pybullet.getVisualShapeData(physics.body, physicsClientId=physics.client)
        meshes = {Path(shape[4].decode()) for shape in shapes if shape[4]}
        assert len(meshes) == 7
        assert all(mesh.is_relative_to(packages / "xarm_description") for mesh in meshes)
    with sim_process(tmp_path, "pkg", *choice.as_args()) as session:
        robot = call(session, "pkg", sim.ROBOT, sim.RobotRequest())
        assert robot.urdf_sha256 == choice.model().urdf_sha256
        assert len(robot.joints) == 6
    unfound = run_sim("--robot", str(urdf))
    assert unfound.returncode == 2
    assert "mesh 'package://xarm_description/meshes/" in unfound.stderr


def run_sim(*flags: str) -> subprocess.CompletedProcess[str]:
    """`velkin sim FLAGS` that is expected to stop at start, on a port nobody listens on."""
    zenoh_flags = ["--mode", "client", "--connect", f"tcp/127.0.0.1:{free_loopback_port()}"]
    return subprocess.run(
        velkin_command("sim", *flags, *zenoh_flags),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


@pytest.mark.parametrize(
    ("initial_q", "message"),
    [
        ("0,0,0", "--initial-q has 3 entries, but panda takes 7, one per joint: panda_joint1, "),
        ("0,0,0,0.5,0,1,0", "panda_joint4 = 0.5 is outside its limits"),
    ],
)
def test_a_wrong_initial_q_exits_2_naming_the_joints(initial_q: str, message: str) -> None:
    result = run_sim("--robot", "panda", "--initial-q", initial_q)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr


def test_a_reset_while_held_holds_the_arm_where_it_was_put() -> None:
    choice = RobotChoice("iiwa")
    with Physics(choice.model()) as physics:
        home = np.array(choice.home())
        physics.reset(home, [0.0] * 7)
        physics.hold()
        physics.reset(home + 0.2, [0.0] * 7)
        physics.step(ONE_SECOND)
        assert physics.state()[0] == pytest.approx(home + 0.2, abs=1e-4)
