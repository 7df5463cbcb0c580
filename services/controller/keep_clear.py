"""What keeps a law's reference clear of the arm itself and of the scene: every law's reference,
in every mode, passes through keep_clear after its own limits (CoreBase._clear), which slows only
what approaches a pair nearer than the influence distance (velkin.robot.clearance), within the
joint bounds of the next period.

A law ramps on from its own last reference, the one before the dampers (`_law_reference` in
pid.py and computed_torque.py): where a damper took the part of a command toward an obstacle,
the rest ramps up as it would, and the tool's target (the PID's line, computed torque's pose
target) moves on as the tool does, keeping no wound-up part toward the obstacle.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from velkin.controller.command import Command
from velkin.controller.tool_tracking import frame_rotation
from velkin.robot.clearance import Cleared, cleared, keeps_every_damper
from velkin.robot.collision import (
    COLLISION,
    DEFAULT_INFLUENCE_M,
    DEFAULT_MARGIN_M,
    CollisionModel,
    Nearest,
)
from velkin.robot.collision_pairs import LinkPair, srdf_disabled
from velkin.robot.collision_shapes import ArmGeometry, UnknownLink
from velkin.robot.diffik import AXES
from velkin.robot.joint_bounds import JointLimits, velocity_bounds
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import add_scene_argument
from velkin.schemas.controller import NearestPair
from velkin.schemas.scene import Scene, load_scene

Array = NDArray[np.float64]
log = logging.getLogger("velkin.controller")


@dataclass(frozen=True)
class CollisionSettings:
    """What the controller keeps clear of (`--scene`, `--self-collision`, `--srdf`) and by how
    much (`--collision-margin`, `--collision-influence`)."""

    scene: Scene | None = None  # the scene file's, read once (velkin.schemas.scene)
    self_collision: bool = False
    srdf: Path | None = None
    disabled: tuple[LinkPair, ...] = ()  # --no-collision-pair's, besides the SRDF's
    margin_m: float = DEFAULT_MARGIN_M
    influence_m: float = DEFAULT_INFLUENCE_M

    @property
    def active(self) -> bool:
        """Whether any distance is kept (a scene given, or the arm's own links)."""
        return self.scene is not None or self.self_collision

    def model(self, body: RigidBody, package_path: str | None = None) -> CollisionModel | None:
        """The collision model of the arm and the scene (None when nothing is kept); ValueError,
        one line, for an SRDF or geometry that cannot be used."""
        if not self.active:
            return None
        if not 0.0 <= self.margin_m < self.influence_m:  # said before any sampling, too
            raise ValueError(
                f"--collision-margin {self.margin_m} must be >= 0 and under "
                f"--collision-influence {self.influence_m}"
            )
        obstacles = [] if self.scene is None else self.scene.obstacles
        try:  # a typo in a flag's pair is said before the arm's own pairs are sampled
            arm = ArmGeometry.of(
                body,
                self_collision=self.self_collision or self.scene is not None,
                disabled=[*([] if self.srdf is None else srdf_disabled(self.srdf)), *self.disabled],
                package_path=package_path,
                named=self.disabled,
            )
        except UnknownLink as error:
            raise ValueError(f"--no-collision-pair {error}") from None
        model = CollisionModel(
            body, obstacles, margin_m=self.margin_m, influence_m=self.influence_m, arm=arm
        )
        return warned(model)


def warned(model: CollisionModel) -> CollisionModel:
    """The model, once every obstacle through a link fixed to the base is warned of: contact no
    motion undoes, and no pair checks it."""
    for pair in model.fixed_overlaps():
        log.warning("%s overlap: the obstacle is through a link fixed to the base", pair)
    return model


def keep_clear(
    collisions: CollisionModel,
    limits: JointLimits,
    reference: Array,
    *,
    previous: Array,
    q: Array,
    dt_s: float,
    metric: Callable[[], Array | None],
) -> tuple[Cleared, Nearest | None]:
    """The reference kept clear at q, moving on from `previous` (the last reference sent), and
    the nearest pair measured with its distance; `metric` gives the controlled rows of the
    tool's Jacobian in a tool mode, None in a joint mode (asked only where a damper binds)."""
    clearance = collisions.clearance(q, reference)  # none where the reference surely keeps
    if keeps_every_damper(reference, clearance):  # most periods: no bounds to work out
        return Cleared(reference, ()), clearance.nearest
    lower, upper, own_lower, own_upper = velocity_bounds(limits, q, previous, dt_s)
    high = np.minimum(own_upper[0], own_upper[1])  # position and velocity: they hold 0
    low = np.maximum(own_lower[0], own_lower[1])
    kept = cleared(reference, clearance, (lower, upper), (low, high), metric())
    return kept, clearance.nearest


def nearest_message(nearest: Nearest | None) -> NearestPair | None:
    """The references' account of the nearest pair measured."""
    if nearest is None:
        return None
    return NearestPair(
        pair=nearest.pair,
        distance_m=nearest.distance,
        first=list(nearest.first),
        second=list(nearest.second),
    )


def tool_rows(command: Command, pose: Array, jacobian: Array, halted: str | None) -> Array | None:
    """What a damper keeps nearest in a tool mode: the command's rows of the Jacobian, in its
    frame (None in a joint mode, or halted: the joint velocities themselves)."""
    if command.mode != "end_effector_velocity" or halted is not None:
        return None
    to_frame = frame_rotation(pose, command.frame)
    framed = jacobian if to_frame is None else to_frame @ jacobian
    return framed[[AXES.index(axis) for axis in command.axes]]


def cleared_by_damper(limiters: Sequence[str]) -> bool:
    """Whether a distance's damper slowed the reference ("collision:A:B")."""
    return bool([name for name in limiters if name.startswith(COLLISION)])


def add_collision_arguments(parser: argparse.ArgumentParser) -> None:
    """What the references keep clear of (docs/safety.md)."""
    add_scene_argument(parser, "keep the arm clear of its obstacles, and of itself")
    parser.add_argument(
        "--self-collision",
        action="store_true",
        help="keep the arm clear of itself, with or without a scene (on with --scene)",
    )
    parser.add_argument(
        "--srdf",
        type=Path,
        metavar="FILE",
        help="an SRDF whose <disable_collisions> pairs are not checked (MoveIt's)",
    )
    parser.add_argument(
        "--no-collision-pair",
        action="append",
        type=link_pair,
        default=[],
        metavar="LINK:LINK",
        help="a pair of the arm's links not checked, besides an SRDF's (repeat it for more)",
    )
    parser.add_argument(
        "--collision-margin",
        type=float,
        default=CollisionSettings.margin_m,
        metavar="M",
        help="the distance every pair keeps, m (default: %(default)s)",
    )
    parser.add_argument(
        "--collision-influence",
        type=float,
        default=CollisionSettings.influence_m,
        metavar="M",
        help="pairs nearer than this slow their approach, m (default: %(default)s)",
    )


def link_pair(text: str) -> LinkPair:
    """`LINK:LINK` as a pair of link names (argparse's type: one line for anything else)."""
    first, colon, second = text.partition(":")
    if not colon or not first or not second or ":" in second:
        raise argparse.ArgumentTypeError(f"{text!r} is not LINK:LINK (two link names)")
    return first, second


def collision_settings(args: argparse.Namespace) -> CollisionSettings:
    """The distances the flags ask to keep (a scene that cannot be used: one line now, before
    any session opens)."""
    return CollisionSettings(
        scene=None if args.scene is None else load_scene(args.scene),
        self_collision=args.self_collision,
        srdf=args.srdf,
        disabled=tuple(args.no_collision_pair),
        margin_m=args.collision_margin,
        influence_m=args.collision_influence,
    )
