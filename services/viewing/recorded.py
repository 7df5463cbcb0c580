"""Which arm a recording, or a message, is of: a run's metadata (velkin.run) names the chain's
joints, and so does each joint state; and whether a message's times fit the view's timelines."""

from __future__ import annotations

import json
import math
from typing import Any, TypeVar

from velkin.recording.foxglove import MAX_NS
from velkin.recording.mcap_io import Run
from velkin.robot.model import RobotModel
from velkin.robot.selection import RobotChoice, choice_from_flags
from velkin.schemas.controller import ControllerReference
from velkin.schemas.sim import JointState
from velkin.schemas.tool import ToolState
from velkin.schemas.trace import ServiceCall


def recorded_json(metadata: dict[str, str], name: str, default: str) -> Any:
    """One JSON value of a recording's run metadata; ValueError naming it when it is not JSON
    (a recording is untrusted)."""
    try:
        return json.loads(metadata.get(name, default))
    except (ValueError, RecursionError):
        raise ValueError(f"the recording's {name} metadata is not JSON") from None


def recorded_choice(metadata: dict[str, str], given: RobotChoice | None) -> RobotChoice:
    """The robot to view a recording as: the one given, else the one the recording's simulator
    was started on (the run metadata's `robot_flags`), else rrbot."""
    if given is not None:
        return given
    flags = recorded_json(metadata, "robot_flags", "[]")
    if not isinstance(flags, list) or not all(isinstance(flag, str) for flag in flags):
        raise ValueError("the recording's robot_flags metadata is not a list of flags")
    return choice_from_flags(flags) if flags else RobotChoice()


def check_recorded_robot(run: Run, model: RobotModel) -> None:
    """ValueError when the recording's metadata names other joints than the model's (a recording
    without them, from a velkin before they were written, passes)."""
    joints = recorded_json(run.metadata, "joints", "null")
    if joints is not None and joints != model.joint_names:
        raise ValueError(
            f"the recording is of {run.metadata.get('robot', '?')!r}, joints {joints}, and the "
            f"view of {model.name!r}, joints {model.joint_names}: give the recording's --robot "
            "(and --base/--tool)"
        )


def state_of_chain(state: JointState, model: RobotModel) -> bool:
    """Whether a joint state is of the model's chain: its joint names (none, from a velkin before
    they were sent, passes on its length) and one value per joint in every vector."""
    names_match = state.name == model.joint_names or not state.name
    dof = len(model.joints)
    return names_match and len(state.position) == len(state.velocity) == len(state.effort) == dof


def reference_of_chain(reference: ControllerReference, model: RobotModel) -> bool:
    """Whether a controller reference has one joint velocity and effort per joint of the chain."""
    return len(reference.joint_velocity) == len(reference.effort) == len(model.joints)


Timed = TypeVar("Timed", JointState, ControllerReference, ToolState, ServiceCall)
#: The largest |sim_time_s| (s) a Rerun timeline holds, in int64 nanoseconds, with room.
MAX_SIM_TIME_S = 9e9


def on_the_timelines(message: Timed) -> bool:
    """Whether a message's times fit Rerun's timelines: a forged stamp_ns or sim_time_s beyond
    them raised OverflowError in the viewer's logging thread."""
    sim_time_s = getattr(message, "sim_time_s", 0.0)
    finite = math.isfinite(sim_time_s) and abs(sim_time_s) < MAX_SIM_TIME_S
    return finite and 0 <= message.stamp_ns < MAX_NS
