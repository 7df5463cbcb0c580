"""Every process runs on the simulator's URDF or not at all: a controller computing efforts for
another arm's dynamics, or a viewer drawing another arm, is worse than none.

A process that starts while a simulator runs asks NS/sim/robot and compares the URDF's SHA-256
with its own; a different one refuses the start (StartupError, exit 2) with both named. So does a
simulator that is up and never says which robot it runs (no reply, asked ROBOT_ASKS times, or one
that is not a robot): the check fails closed. A simulator that appears later is caught by its
joint states: their `name` must be the chain's.
"""

from __future__ import annotations

import logging
import time

import msgspec
import zenoh

from velkin.process import StartupError
from velkin.schemas.sim import ROBOT, RobotReply, RobotRequest
from velkin.transport.rpc import NoReply, RemoteError, call
from velkin.transport.streams import alive_tokens

log = logging.getLogger(__name__)
#: How long a fresh session keeps looking for a simulator's token before it takes "none".
DISCOVERY_S = 1.0
#: How many times a live simulator is asked for its robot before the process gives up.
ROBOT_ASKS = 3


class OtherRobot(StartupError):
    """The simulator runs another URDF than this process was started on."""


def check_same_robot(
    session: zenoh.Session,
    namespace: str,
    *,
    urdf_sha256: str,
    joint_names: list[str],
    who: str,
    wait_s: float = 0.0,
) -> RobotReply | None:
    """The simulator's robot when one is live (waiting up to wait_s for one), None when none is;
    OtherRobot when it runs another URDF or chain. A session that has just opened may not see the
    tokens already up for a moment: it looks for at least DISCOVERY_S."""
    deadline = time.monotonic() + max(wait_s, DISCOVERY_S)
    while not alive_tokens(session, namespace, "sim", timeout_s=0.5):
        if time.monotonic() >= deadline:
            return None
        time.sleep(0.05)
    robot = ask_robot(session, namespace, timeout_s=max(wait_s, 2.0), who=who)
    if robot is None:
        return None
    names = [j.name for j in robot.joints]
    if robot.urdf_sha256 != urdf_sha256:
        raise OtherRobot(
            f"{who} was started on a URDF with SHA-256 {urdf_sha256[:12]}..., but the simulator "
            f"under {namespace!r} runs {robot.name!r} with SHA-256 {robot.urdf_sha256[:12]}...: "
            "start both with the same --robot"
        )
    if names != joint_names:
        raise OtherRobot(
            f"{who} controls the chain {joint_names}, but the simulator's is {names} "
            f"({robot.base_link} to {robot.tool_link}): start both with the same --base/--tool"
        )
    return robot


def ask_robot(
    session: zenoh.Session, namespace: str, *, timeout_s: float, who: str
) -> RobotReply | None:
    """The live simulator's robot, asked up to ROBOT_ASKS times; None when its token went away
    meanwhile (no simulator: nothing to check); StartupError when it stays up and never says."""
    reason = ""
    for _ in range(ROBOT_ASKS):
        try:
            return call(session, namespace, ROBOT, RobotRequest(), timeout_s=timeout_s)
        except (NoReply, RemoteError, msgspec.DecodeError) as error:  # lost, refused, not one
            reason = " ".join(str(error).split())[:200]
            log.debug("cannot ask the simulator for its robot (%s); asking again", reason)
        if not alive_tokens(session, namespace, "sim", timeout_s=0.5):
            return None
    raise StartupError(
        f"{who} cannot learn the robot of the simulator under {namespace!r} (asked "
        f"{ROBOT_ASKS} times: {reason}): it does not start beside a robot it cannot check"
    )
