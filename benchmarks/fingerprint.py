"""A run's fingerprint: the SHA-256 of every joint state of a fixed in-process lockstep run (the
real simulator and controller core, no Zenoh), to tell whether a change to the period's code
changed what the arm does, to the last bit. Run it in two clones, before and after:

    python benchmarks/fingerprint.py [--robot rrbot|panda|...] [--periods 1500] [--scene]

rrbot (the PID law): the tool at vy = 0.2 m/s for --periods periods, then the joints at
(0.3, -0.5, 0.1) rad/s (m/s) as long. Any other arm (computed torque): the tool at vy = 0.05 m/s
on all six rows. With --scene (an arm other than rrbot): a table 8 cm below the tool, the
arm's own pairs checked too, the tool commanded down and along it at 0.05 m/s each, so that its
dampers bind. Speed-ups that keep the arithmetic (a loop on floats for numpy's, a cache) keep
the fingerprint; one that reorders a sum may change the last bit, and then this says so.
"""

from __future__ import annotations

import argparse
import hashlib

import msgspec
import numpy as np

from velkin.controller.profiles import choose_profile
from velkin.robot.catalog import load_model
from velkin.robot.collision import CollisionModel
from velkin.scenarios.local_loop import Loop, control_loop
from velkin.schemas.kinematics import TWIST_AXES
from velkin.schemas.scene import Scene


def run(loop: Loop, periods: int, digest: hashlib._Hash) -> None:
    """`periods` lockstep periods, each joint state into the digest."""
    for _ in range(periods):
        loop.run(loop.simulator.config.period_s)
        state = loop.simulator.state
        digest.update(repr((state.position, state.velocity, state.effort)).encode())


def add_table(loop: Loop) -> None:
    """A table 30 cm square, its top 8 cm below the tool, in the physics and kept clear of by
    the core."""
    body = loop.core.dynamics
    x, y, z = body.tool_pose(np.array(loop.simulator.state.position))[:3, 3].tolist()
    table = {"name": "table", "box": [0.3, 0.3, 0.04], "position": [x, y, z - 0.1]}
    obstacles = msgspec.convert({"obstacles": [table]}, type=Scene).obstacles
    loop.simulator.physics.add_scene(obstacles)
    loop.core.collisions = CollisionModel(body, obstacles)


def fingerprint(robot: str, periods: int, *, scene: bool = False) -> tuple[str, list[float]]:
    """The digest of the run, and the arm's last joint positions."""
    model = load_model(robot)
    profile = choose_profile("auto", model)
    digest = hashlib.sha256()
    with control_loop(profile, model=model) as loop:
        if scene:
            add_table(loop)
            twist = (0.0, 0.05, -0.05, 0.0, 0.0, 0.0)
            loop.core.set_command("end_effector_velocity", twist, None, axes=TWIST_AXES)
        elif profile.law == "pid":
            loop.core.set_command("end_effector_velocity", (0.0, 0.2, 0.0), None)
            run(loop, periods, digest)
            loop.core.set_command("joint_velocity", (0.3, -0.5, 0.1), None)
        else:
            twist = (0.0, 0.05, 0.0, 0.0, 0.0, 0.0)
            loop.core.set_command("end_effector_velocity", twist, None, axes=TWIST_AXES)
        run(loop, periods, digest)
        return digest.hexdigest(), list(loop.simulator.state.position)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robot", default="rrbot", help="the arm (default: rrbot)")
    parser.add_argument("--periods", type=int, default=1500, help="periods of each command")
    parser.add_argument(
        "--scene", action="store_true", help="a table under the tool, commanded down onto it"
    )
    args = parser.parse_args()
    if args.scene and args.robot == "rrbot":
        parser.error("--scene takes an arm of six rows (rrbot's tool is commanded on three)")
    digest, position = fingerprint(args.robot, args.periods, scene=args.scene)
    print(f"{args.robot}: {digest} (last q {position})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
