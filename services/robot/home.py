"""The home configuration: where the simulator starts and the scenarios begin, unless told.

A robot velkin knows by name may carry one (rrbot: the original's Task 3 start). Any other is
chosen from the URDF, the same way for every arm: of the mid-range configuration and
HOME_CANDIDATES deterministic draws from the middle half of every joint's range (continuous joints
within +-pi/2), the one whose Jacobian is best conditioned, each configuration scored by

    sigma_k(diag(1, 1, 1, L, L, L) J(q)) * min(1, 4 * margin(q))

sigma_k the k-th largest singular value (k = min(6, N): the arm's weakest direction), L the
tool's distance from the base at mid-range (angular rows in m/s per rad/s, so that both kinds of
row weigh alike), margin the smallest distance to a position limit as a share of the joint's range
(a joint within a quarter of its range from a limit scores less).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.model import RobotModel

Array = NDArray[np.float64]
HOME_CANDIDATES = 512
HOME_SEED = 0
#: Half the span draws cover for a joint without limits (rad).
UNLIMITED_HALF_SPAN = math.pi / 2


def _ranges(model: RobotModel) -> tuple[Array, Array, Array]:
    lower, upper = np.array(model.position_lower), np.array(model.position_upper)
    bounded = np.isfinite(lower) & np.isfinite(upper)
    low, high = np.where(bounded, lower, 0.0), np.where(bounded, upper, 0.0)
    mid = (low + high) / 2.0
    half = np.where(bounded, (high - low) / 2.0, UNLIMITED_HALF_SPAN)
    return mid, half, bounded


def home_scores(model: RobotModel, q: Array) -> Array:
    """The score above of each configuration of a batch (M, N)."""
    kinematics = ChainKinematics(model)
    mid, half, bounded = _ranges(model)
    reach = max(float(np.linalg.norm(kinematics.forward_position(mid)[0])), 0.1)
    weights = np.array([1.0, 1.0, 1.0, reach, reach, reach])[:, None]
    sigma = np.linalg.svd(weights * kinematics.jacobian(q), compute_uv=False)
    weakest = sigma[:, min(6, q.shape[1]) - 1]
    span = np.where(bounded, 2.0 * half, 1.0)
    room = np.where(bounded, np.minimum(q - (mid - half), (mid + half) - q) / span, 0.5)
    scores: Array = weakest * np.minimum(1.0, 4.0 * room.min(axis=1))
    return scores


def choose_home(model: RobotModel) -> tuple[float, ...]:
    """The best-scoring configuration (see the module's docstring)."""
    mid, half, _ = _ranges(model)
    draws = np.random.default_rng(HOME_SEED).uniform(-0.5, 0.5, size=(HOME_CANDIDATES, mid.size))
    candidates = np.vstack([mid, mid + draws * half])
    best = int(np.argmax(home_scores(model, candidates)))
    return tuple(float(v) for v in candidates[best])
