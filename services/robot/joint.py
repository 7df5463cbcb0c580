"""One URDF joint as velkin reads it: its type, where it sits in its parent, how it moves and how
far. The model (velkin.robot.model) parses joints into this; the chain (velkin.robot.chain) walks
them."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

JointType = Literal["revolute", "continuous", "prismatic", "fixed"]
MOVABLE_TYPES = ("revolute", "continuous", "prismatic")
Matrix4 = NDArray[np.float64]


@dataclass(frozen=True)
class Joint:
    """One URDF joint: where it sits in its parent, how it moves and how far."""

    name: str
    type: JointType
    parent: str
    child: str
    parent_from_joint: Matrix4
    axis: NDArray[np.float64]
    lower: float | None
    upper: float | None
    effort_limit: float | None
    velocity_limit: float | None
    damping: float
    mimic: str | None = None  # the joint this one mimics, if it has a <mimic> element

    @property
    def actuated(self) -> bool:
        """True for joints that move (everything but fixed)."""
        return self.type != "fixed"

    @property
    def lock_position(self) -> float:
        """Where the joint is held when it is locked: 0 clamped into its position limits."""
        low = -math.inf if self.lower is None else self.lower
        high = math.inf if self.upper is None else self.upper
        return min(max(0.0, low), high)
