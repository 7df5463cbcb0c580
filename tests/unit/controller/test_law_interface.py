"""A control law answers for itself what the queryables ask (which tool rows and frames it
follows, which pose goals, its gain bounds): a third law plugs in with no handler changed, and
no handler names a concrete law."""

from __future__ import annotations

import ast
from collections.abc import Iterator, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from paths import REPO

from velkin.controller.gain_bounds import GainCheck
from velkin.controller.gains import Gains
from velkin.controller.handlers import ControllerHandlers
from velkin.controller.period import CoreBase
from velkin.controller.profiles import velkin_profile
from velkin.robot.catalog import load_model
from velkin.robot.rigid_body import RigidBody
from velkin.schemas import controller as msg
from velkin.schemas.controller import ControllerReference, Frame
from velkin.schemas.sim import JointState
from velkin.transport.rpc import ServiceError

CONTROLLER = REPO / "services" / "controller"
#: The modules that serve any law: they take a CoreBase and never ask which one it is.
LAW_BLIND = ("handlers.py", "replies.py", "loop.py", "tool_stream.py", "service.py")
LAW_MODULES = ("velkin.controller.pid", "velkin.controller.computed_torque")


class SmallGains:
    """A third law's bounds: kp at most 1."""

    def violations(self, gains: Gains, in_force: Gains | None = None) -> list[str]:
        del in_force
        return [f"kp {kp} over 1" for kp in gains.kp if kp > 1.0]


class VerticalOnly(CoreBase):
    """A third law, as small as a law can be: it follows vz in the world frame and holds still."""

    @property
    def tool_axes(self) -> tuple[str, ...]:
        return ("vz",)

    def tool_command_refusal(self, axes: Sequence[str], frame: Frame) -> str | None:
        return None if (tuple(axes), frame) == (("vz",), "world") else "vz only"

    def pose_goal_refusal(
        self, position: Sequence[float], orientation: Sequence[float] | None
    ) -> str | None:
        del position
        return "no pose goals" if orientation is not None else None

    def gain_bounds(self) -> GainCheck:
        return SmallGains()

    def tool_pose(self, q: Sequence[float]) -> np.ndarray:
        del q
        return np.eye(4)

    def _restart_from(self, state: JointState) -> None:
        pass

    def _control(self, state: JointState, dt_s: float) -> ControllerReference:
        raise NotImplementedError  # never run here

    def velocity_reference(self) -> np.ndarray:
        return np.zeros(len(self.model.joints))

    def velocity_gains(self, inertia: np.ndarray) -> np.ndarray:
        return np.zeros_like(inertia)


@pytest.fixture
def third_law() -> Iterator[VerticalOnly]:
    model = load_model("rrbot")
    profile = velkin_profile()
    profile = replace(profile, gains=profile.gains.with_values(kp=[1.0] * 3))
    dynamics = RigidBody(model)
    try:
        yield VerticalOnly(
            profile, model, dynamics, acceleration_limits=(4.0,) * 3, effort_valid_s=0.1,
            drive_valid_s=0.1,
        )  # fmt: skip
    finally:
        dynamics.close()


def test_a_third_law_answers_the_handlers_questions_itself(third_law: VerticalOnly) -> None:
    handlers = ControllerHandlers(third_law)
    with pytest.raises(ServiceError, match="vz only"):
        handlers.end_effector_velocity(msg.EndEffectorVelocityCommand(vx=0.1))
    reply = handlers.end_effector_velocity(msg.EndEffectorVelocityCommand(vz=0.1))
    assert reply.accepted
    assert reply.axes == ["vz"]
    assert handlers.mode(msg.ModeRequest(mode="end_effector_velocity")).axes == ["vz"]
    pose = msg.EndEffectorPoseCommand(position=[0, 0, 1], orientation=[0, 0, 0, 1])
    with pytest.raises(ServiceError, match="no pose goals"):
        handlers.end_effector_pose(pose)
    with pytest.raises(ServiceError, match=r"kp 2\.0 over 1"):
        handlers.gains(msg.GainsRequest(kp=[2.0, 1.0, 1.0]))


def _law_questions(path: Path) -> list[str]:
    """Where a module asks which law it serves: an import of a law's module, an isinstance on
    a core, a comparison with a profile's law."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module in LAW_MODULES:
            found.append(f"{path.name}:{node.lineno} imports {node.module}")
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "isinstance":
            found.append(f"{path.name}:{node.lineno} isinstance")
        if isinstance(node, ast.Compare):
            names = [n.attr for n in ast.walk(node) if isinstance(n, ast.Attribute)]
            if "law" in names:
                found.append(f"{path.name}:{node.lineno} compares a law")
    return found


@pytest.mark.parametrize("name", LAW_BLIND)
def test_the_modules_that_serve_any_law_never_ask_which(name: str) -> None:
    assert _law_questions(CONTROLLER / name) == []


def test_the_check_finds_a_handler_that_asks(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text(
        "from velkin.controller.pid import PidCore\n"
        "def f(core, profile):\n"
        "    return isinstance(core, PidCore) or profile.law == 'pid'\n"
    )
    assert len(_law_questions(bad)) == 3
