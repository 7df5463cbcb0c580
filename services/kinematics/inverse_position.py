"""Inverse position requests: rrbot's closed form (its solutions turned to the orientation, when
one is given), numerical inverse kinematics (velkin.robot.inverse_position) for any other chain."""

from __future__ import annotations

import numpy as np

from velkin.kinematics.served import ServedChain
from velkin.kinematics.vectors import Array, batch, matching, rows_of
from velkin.robot.inverse_position import (
    quaternion_matrix,
    rotation_vector,
    solve_inverse_position,
)
from velkin.robot.kinematics import Kinematics
from velkin.schemas import kinematics as msg
from velkin.transport.rpc import ServiceError

#: How far (rad) the closed form's tool may turn from a requested orientation: the numerical
#: solver's own tolerance.
ORIENTATION_TOLERANCE_RAD = 1e-6


def inverse_position(
    served: ServedChain, request: msg.InversePositionRequest
) -> msg.InversePositionReply:
    """Every solution for each position of the request, or ServiceError saying why one has none."""
    position = rows_of(request.position)
    orientation = None
    if request.orientation is not None:
        orientation = matching(rows_of(request.orientation), "orientation", position, "position")
        norms = np.linalg.norm(orientation, axis=1)
        if np.any(norms < 1e-9):
            index = int(np.argmin(norms))
            raise ServiceError(
                f"`orientation` must be a unit quaternion [x, y, z, w] (any nonzero one is "
                f"normalised): got {orientation[index].tolist()}"
            )
        orientation = orientation / norms[:, None]
    if served.closed is not None:
        return _closed_form(served.closed, position, orientation)
    return _numerical(served, position, orientation)


def _closed_form(
    kinematics: Kinematics, position: Array, orientation: Array | None
) -> msg.InversePositionReply:
    """Every solution; with an orientation, those that turn the tool to it."""
    solutions, count = kinematics.inverse_position(position)
    targets, counts = np.atleast_2d(position), np.atleast_1d(count)
    unreachable = np.flatnonzero(counts == 0)
    if unreachable.size:
        index = int(unreachable[0])
        where = _named(targets, index, position.ndim)
        raise ServiceError(f"{where} is {kinematics.reach_error(targets[index])}")
    per_position = [s[:n] for s, n in zip(np.reshape(solutions, (-1, 2, 3)), counts, strict=True)]
    if orientation is not None:
        per_position = [
            _turned_to(kinematics, found, quaternion, where=_named(targets, index, position.ndim))
            for index, (found, quaternion) in enumerate(zip(per_position, orientation, strict=True))
        ]
    listed = [s.tolist() for s in per_position]
    return msg.InversePositionReply(solutions=listed if position.ndim == 2 else listed[0])


def _named(targets: Array, index: int, dimensions: int) -> str:
    """How an error names one position of the request: `position[i] [x, y, z]` in a batch."""
    return f"position{f'[{index}]' if dimensions == 2 else ''} {targets[index].tolist()}"


def _turned_to(kinematics: Kinematics, solutions: Array, quaternion: Array, *, where: str) -> Array:
    """The solutions (n, 3) whose tool is turned to the unit quaternion, or ServiceError."""
    rotations = kinematics.forward_position(solutions)[1][:, :3, :3]
    difference = quaternion_matrix(quaternion) @ rotations.transpose(0, 2, 1)
    angles = np.linalg.norm(rotation_vector(difference), axis=1)
    kept: Array = solutions[angles <= ORIENTATION_TOLERANCE_RAD]
    if len(kept) == 0:
        raise ServiceError(
            f"{where} with orientation {quaternion.tolist()} (x, y, z, w) is "
            f"out of reach: the closest of the {len(solutions)} closed-form solutions there "
            f"turns the tool {float(angles.min()):.3g} rad from it"
        )
    return kept


def _numerical(
    served: ServedChain, position: Array, orientation: Array | None
) -> msg.InversePositionReply:
    targets = batch(position)
    if len(targets) > msg.MAX_NUMERICAL_TARGETS:
        raise ServiceError(
            f"{len(targets)} positions: a numerical inverse position request holds at most "
            f"{msg.MAX_NUMERICAL_TARGETS} (each takes 10 to 100 ms); send several requests"
        )
    found = []
    for index, target in enumerate(targets):
        where = f"position[{index}]: " if position.ndim == 2 else ""
        try:
            result = solve_inverse_position(
                served.chain,
                served.model,
                target,
                None if orientation is None else orientation[index],
            )
        except ValueError as error:
            raise ServiceError(f"{where}{error}") from None
        if not result.found:
            raise ServiceError(f"{where}{result.reason}")
        found.append(result.solutions.tolist())
    return msg.InversePositionReply(solutions=found if position.ndim == 2 else found[0])
