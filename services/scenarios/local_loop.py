"""The control loop in one process, without Zenoh: the Simulator and a law's core in lockstep.

The floor that the multi-process loop is measured against (benchmarks/), and a quick way for tests
to drive the real controller on the real physics.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

from velkin.controller.laws import build_core
from velkin.controller.period import CoreBase
from velkin.controller.profiles import Profile, velkin_profile
from velkin.robot.catalog import home_position
from velkin.robot.model import RobotModel
from velkin.robot.rigid_body import RigidBody
from velkin.schemas.controller import ControllerReference
from velkin.schemas.sim import DriveCommand, EffortCommand, JointState
from velkin.sim.config import SimConfig
from velkin.sim.physics import Physics
from velkin.sim.simulator import Simulator


@dataclass
class Loop:
    """Run periods and keep what they published."""

    simulator: Simulator
    core: CoreBase
    states: list[JointState] = field(default_factory=list)
    efforts: list[EffortCommand | DriveCommand] = field(default_factory=list)
    references: list[ControllerReference] = field(default_factory=list)

    def command_tool(self, vx: float, vy: float, vz: float) -> None:
        """The tool at (vx, vy, vz) m/s on every row the law follows (any angular one at 0)."""
        linear = {"vx": vx, "vy": vy, "vz": vz}
        axes = self.core.tool_axes
        values = [linear.get(axis, 0.0) for axis in axes]
        self.core.set_command("end_effector_velocity", values, None, axes=axes)

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / self.simulator.config.period_s)):
            state = self.simulator.state
            effort, reference = self.core.update(state)
            self.efforts.append(effort)
            if reference is not None:
                self.references.append(reference)
            self.simulator.on_command(effort)


@contextmanager
def control_loop(
    profile: Profile | None = None,
    *,
    initial_q: tuple[float, ...] | None = None,
    model: RobotModel | None = None,
) -> Iterator[Loop]:
    """A lockstep loop of the real simulator and controller core, all in this process: rrbot
    unless a model is given, from its home unless initial_q is."""
    with Physics(model) as physics, RigidBody(physics.model) as dynamics:
        loop_states: list[JointState] = []
        start = initial_q or home_position(physics.model)
        simulator = Simulator(
            physics, SimConfig(clock="lockstep", initial_q=start), loop_states.append
        )
        core = build_core(profile or velkin_profile(), physics.model, dynamics)
        loop = Loop(simulator, core, states=loop_states)
        yield loop
