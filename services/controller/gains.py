"""The gains every law is tuned by (Gains, replaced whole when changed), and the per-joint
vectors they and the PID law are made of."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

Vector = tuple[float, ...]


def vector(values: Iterable[float]) -> Vector:
    """A tuple of floats from any sequence of numbers (an array's by tolist: float() of each of
    numpy's scalars costs several times as much)."""
    if isinstance(values, np.ndarray):
        return tuple(values.tolist())
    return tuple(map(float, values))


#: Hz: the low-pass cutoff of the PID's derivative term where a profile names none.
DERIVATIVE_CUTOFF_HZ = 50.0


@dataclass(frozen=True)
class Gains:
    """Velocity-loop gains per joint, and what shapes the output."""

    kp: Vector
    ki: Vector
    kd: Vector
    saturation: Vector  # |effort| <= saturation, N m or N
    deadband: Vector  # inside |error| < deadband the previous effort is held (the original's rule)
    derivative_cutoff_hz: float = DERIVATIVE_CUTOFF_HZ  # 0: no filter
    end_stop_effort_n: float | None = None  # the original held joint 3 with +9.8 N at its stops

    @classmethod
    def make(
        cls,
        *,
        kp: Sequence[float],
        ki: Sequence[float],
        kd: Sequence[float],
        saturation: Sequence[float],
        deadband: Sequence[float] | None = None,
        derivative_cutoff_hz: float = DERIVATIVE_CUTOFF_HZ,
        end_stop_effort_n: float | None = None,
    ) -> Gains:
        """Gains from plain sequences."""
        return cls(
            kp=vector(kp),
            ki=vector(ki),
            kd=vector(kd),
            saturation=vector(saturation),
            deadband=vector(deadband or [0.0] * len(kp)),
            derivative_cutoff_hz=derivative_cutoff_hz,
            end_stop_effort_n=end_stop_effort_n,
        )

    def with_values(self, **values: Sequence[float]) -> Gains:
        """A copy with some of kp, ki, kd, saturation, deadband replaced."""
        changed: dict[str, Any] = {name: vector(v) for name, v in values.items()}
        return replace(self, **changed)
