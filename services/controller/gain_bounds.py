"""The bounds a velocity loop's gains must keep to stay stable on this robot, derived from the
URDF's dynamics (M(q) and g(q) sampled over the joints' ranges) and the control period."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from velkin.controller.gains import Gains, Vector
from velkin.controller.profiles import PROFILES, Profile
from velkin.robot.model import RobotModel
from velkin.robot.rigid_body import RigidBody


class GainCheck(Protocol):
    """What the gains queryable asks of a law's bounds (GainBounds, ComputedTorqueGainBounds)."""

    def violations(self, gains: Gains, in_force: Gains | None = None) -> list[str]:
        """What is wrong with `gains`, one line each; empty when they are safe."""
        ...


@dataclass(frozen=True)
class JointInertia:
    """What sampling M(q) and g(q) over the joints' ranges finds, per joint."""

    lightest: Vector  # min of 1 / (M^-1)_ii: the inertia felt when the coupled joints give way
    heaviest: Vector  # max of M_ii
    gravity: Vector  # max of |g_i|
    groups: tuple[tuple[int, ...], ...]  # joints coupled through M somewhere in the range


def joint_samples(model: RobotModel, *, per_turn: int = 13, per_range: int = 5) -> list[Vector]:
    """Configurations over the joints' ranges: a full turn where a joint has none. The grids
    hold both ends, so rrbot's extremes (stretched at q2 = 0, folded at q2 = pi) are sampled."""
    axes = [
        np.linspace(low, high, per_range)
        if math.isfinite(low) and math.isfinite(high)
        else np.linspace(-math.pi, math.pi, per_turn)
        for low, high in zip(model.position_lower, model.position_upper, strict=True)
    ]
    return [tuple(float(v) for v in q) for q in itertools.product(*axes)]


def sample_inertia(dynamics: RigidBody, samples: Sequence[Vector]) -> JointInertia:
    """The inertia and gravity each joint can meet over `samples`."""
    masses = np.array([dynamics.mass_matrix(q) for q in samples])
    free = 1.0 / np.diagonal(np.linalg.inv(masses), axis1=1, axis2=2)
    diagonal = np.diagonal(masses, axis1=1, axis2=2)
    scale = np.sqrt(diagonal[:, :, None] * diagonal[:, None, :])
    reach = (np.abs(masses) > 1e-9 * scale).any(axis=0).astype(int)
    for _ in range(len(reach)):  # joints coupled to joints coupled to i, and so on
        reach = np.minimum(reach @ reach, 1)
    groups = sorted({tuple(int(j) for j in np.flatnonzero(row)) for row in reach})
    gravity = np.abs([dynamics.gravity(q) for q in samples]).max(axis=0)
    return JointInertia(
        lightest=tuple(free.min(axis=0).tolist()),
        heaviest=tuple(diagonal.max(axis=0).tolist()),
        gravity=tuple(gravity.tolist()),
        groups=tuple(groups),
    )


#: The velocity loop's stability budgets, each shared by the joints coupled through M: the sums of
#: kp dt / m, kd / m and ki dt^2 / m over a group stay within these (see GainBounds).
BUDGETS: dict[str, float] = {"kp": 0.5, "kd": 0.5, "ki": 0.01}
PI_DAMPING = 0.5  # least damping ratio kp / (2 sqrt(ki m)) of the PI loop at the heaviest m
SETTLE_S = 0.5  # longest time constant m / kp of the velocity error, at the heaviest m
STOP_ACCELERATION_SHARE = 0.25  # of the acceleration limit, that a saturated joint can still give
DEADBAND_SHARE = 0.02  # of the velocity limit: the most a deadband may let the speed stray
BOUNDED = ("kp", "ki", "kd", "saturation", "deadband")
_POWER_OF_DT = {"kp": 1, "kd": 0, "ki": 2}


@dataclass(frozen=True)
class GainBounds:
    """The gains that keep a profile's velocity loop stable on this robot, from its URDF.

    One period of the loop, effort held over it: v+ = v + dt M^-1 (Kp e + Ki sum(e) dt - Kd a).
    - kp: the error shrinks by I - dt M^-1 Kp, stable while dt lambda_max(M^-1 Kp) < 2, and
      lambda_max <= trace = sum_i kp_i dt (M^-1)_ii. So the sum of kp_i dt / m_i over joints
      coupled through M (m_i = min 1 / (M^-1)_ii, the inertia joint i feels when the joints
      coupled to it give way) is kept within 0.5: stable with up to two periods of delay (the
      realtime loop's; the limit there is 0.618), no period removing over half the error. The
      diagonal rule kp_i <= M_ii / dt is not safe: joint 2 feels 0.13 kg m^2, not 1.29, when
      the arm is stretched, and kp = (585, 1288) rang there. And kp >= m / SETTLE_S at the
      heaviest m: with kp = 0 only the joint's own damping brought it to rest after a stop.
    - kd (on the measured acceleration) alone gives the root -kd/m: the sum of kd_i / m_i is kept
      within 0.5, so that kp and kd together keep g + 2c < 2 (the Jury test) with room.
    - ki: the PI's natural frequency sqrt(ki/m) stays within 0.1 / dt (the sum of ki dt^2 / m),
      and its damping ratio kp / (2 sqrt(ki m)) at the heaviest m at least PI_DAMPING: a lightly
      damped integral fed by delays and saturation is what made ki = 1e6 run away.
    - saturation: at least the largest gravity effort plus what gives STOP_ACCELERATION_SHARE of the
      acceleration limit at the heaviest m (so that stop brings the arm to rest), at most the
      URDF's effort limit (the simulator clips there anyway).
    - deadband: at most DEADBAND_SHARE of the velocity limit (the speed error it tolerates).
    A profile's own defaults are always allowed back, and gains no larger than them: the
    original's kp at 100 Hz use 2.4 of the 0.5 (it rings near full stretch, as the original did).
    """

    joints: tuple[str, ...]
    inertia: JointInertia
    dt_s: float
    saturation_low: Vector
    saturation_high: Vector
    deadband_high: Vector
    defaults: Gains

    @classmethod
    def derive(
        cls, profile: Profile, model: RobotModel, dynamics: RigidBody, acceleration: Vector
    ) -> GainBounds:
        """`profile`'s bounds at its rate, from the URDF's M(q) and g(q); the defaults let back
        are the shipped profile's, not gains given on a command line."""
        inertia = sample_inertia(dynamics, joint_samples(model))
        shipped = PROFILES[profile.name]() if profile.name in PROFILES else profile
        braking = zip(inertia.gravity, acceleration, inertia.heaviest, strict=True)
        return cls(
            joints=tuple(model.joint_names),
            inertia=inertia,
            dt_s=1.0 / profile.rate_hz,
            saturation_low=tuple(g + STOP_ACCELERATION_SHARE * a * m for g, a, m in braking),
            saturation_high=model.effort_limits,
            deadband_high=tuple(DEADBAND_SHARE * v for v in model.velocity_limits),
            defaults=shipped.gains,
        )

    def weights(self, name: str) -> Vector:
        """Each joint's share of `name`'s budget per unit of gain."""
        return tuple(self.dt_s ** _POWER_OF_DT[name] / m for m in self.inertia.lightest)

    def coupled(self, i: int) -> list[int]:
        """The other joints that share joint i's budgets."""
        return [j for j in next(g for g in self.inertia.groups if i in g) if j != i]

    def range_of(self, name: str, gains: Gains, i: int) -> tuple[float, float]:
        """What joint i's `name` may be, given the rest of `gains`."""
        default = getattr(self.defaults, name)[i]
        if name == "saturation":
            return min(self.saturation_low[i], default), max(self.saturation_high[i], default)
        if name == "deadband":
            return 0.0, max(self.deadband_high[i], default)
        values, defaults = getattr(gains, name), getattr(self.defaults, name)
        weights, heaviest = self.weights(name), self.inertia.heaviest[i]
        used = sum(weights[j] * values[j] for j in self.coupled(i))
        upper = max((BUDGETS[name] - used) / weights[i], 0.0)
        if name == "ki":
            upper = min(upper, gains.kp[i] ** 2 / (4 * PI_DAMPING**2 * heaviest))
        if all(values[j] <= defaults[j] for j in self.coupled(i)):
            upper = max(upper, default)
        low = min(heaviest / SETTLE_S, default) if name == "kp" else 0.0
        return low, max(upper, low)  # [low, low]: the coupled joints have spent the budget

    def violations(self, gains: Gains, in_force: Gains | None = None) -> list[str]:
        """What is wrong with `gains`, one line per gain and joint out of its range.

        Where coupled joints overspend a shared budget, the joints whose gain is `in_force`
        already are not blamed while another one changed (kp 1e6 on joint 2 alone is joint 2's
        fault, not joint 1's).
        """
        complaints = []
        for name in BOUNDED:
            values = getattr(gains, name)
            changed = [
                in_force is None or v != getattr(in_force, name)[i] for i, v in enumerate(values)
            ]
            for i, value in enumerate(values):
                low, high = self.range_of(name, gains, i)
                if low * (1 - 1e-5) <= value <= high * (1 + 1e-5):  # 6 digits are shown
                    continue
                if not changed[i] and any(changed[j] for j in self.coupled(i)):
                    continue
                complaints.append(
                    f"{name} for {self.joints[i]} must be within [{low:.6g}, {high:.6g}]"
                    f"{self._given(name, gains, i)}, got {value:.10g}"
                )
        return complaints

    def _given(self, name: str, gains: Gains, i: int) -> str:
        """What else the range depends on: the budget it shares, the kp it is damped by."""
        if name not in BUDGETS:
            return ""
        given = []
        if coupled := self.coupled(i):
            group, weights = sorted([i, *coupled]), self.weights(name)
            values = ", ".join(f"{getattr(gains, name)[j]:g} on {self.joints[j]}" for j in coupled)
            shares = " + ".join(
                f"{name}[{self.joints[j]}] / {BUDGETS[name] / weights[j]:.6g}" for j in group
            )
            defaults = getattr(self.defaults, name)
            if sum(weights[j] * defaults[j] for j in group) > BUDGETS[name]:
                shares += f", or each at most the profile's own {[defaults[j] for j in group]}"
            given.append(f"{name} {values}, where coupled joints share {shares} <= 1")
        if name == "ki":
            given.append(f"kp {gains.kp[i]:g} for a damping ratio >= {PI_DAMPING}")
        return f" (given {' and '.join(given)})" if given else ""


@dataclass(frozen=True)
class ComputedTorqueGainBounds:
    """The gains of the computed-torque law (computed_torque.py) that keep its loop stable, for
    any arm.

    With the model exact the velocity error obeys e+ = (1 - Kv dt) e - Ki dt^2 sum(e): kp (Kv,
    1/s) within [1 / SETTLE_S, 0.5 / dt] (no period removing over half the error, stable with
    two periods of delay), ki (Ki, 1/s^2) within [0, min(Kv^2 / (4 PI_DAMPING^2), (0.1 / dt)^2)]
    (a damping ratio of at least PI_DAMPING, a natural frequency within 0.1 / dt); kd is not used
    (0); saturation within (0, the URDF's effort limit]; deadband at most DEADBAND_SHARE of the
    velocity limit.
    """

    joints: tuple[str, ...]
    dt_s: float
    effort_limits: Vector
    deadband_high: Vector

    @classmethod
    def derive(cls, profile: Profile, model: RobotModel) -> ComputedTorqueGainBounds:
        return cls(
            joints=tuple(model.joint_names),
            dt_s=1.0 / profile.rate_hz,
            effort_limits=model.effort_limits,
            deadband_high=tuple(DEADBAND_SHARE * v for v in model.velocity_limits),
        )

    def range_of(self, name: str, gains: Gains, i: int) -> tuple[float, float]:
        """What joint i's `name` may be, given the rest of `gains`."""
        if name == "kp":
            return 1.0 / SETTLE_S, 0.5 / self.dt_s
        if name == "ki":
            return 0.0, min(gains.kp[i] ** 2 / (4 * PI_DAMPING**2), (0.1 / self.dt_s) ** 2)
        if name == "kd":
            return 0.0, 0.0
        if name == "saturation":
            return 0.0, self.effort_limits[i]
        return 0.0, self.deadband_high[i]

    def violations(self, gains: Gains, in_force: Gains | None = None) -> list[str]:
        """What is wrong with `gains`, one line per gain and joint out of its range."""
        del in_force  # the joints share no budget: each is judged alone
        complaints = []
        for name in BOUNDED:
            for i, value in enumerate(getattr(gains, name)):
                low, high = self.range_of(name, gains, i)
                inside = low * (1 - 1e-5) <= value <= high * (1 + 1e-5)
                if inside and (value > 0 or name != "saturation"):
                    continue
                unit = {"kp": " (1/s)", "ki": " (1/s^2)"}.get(name, "")
                complaints.append(
                    f"{name}{unit} for {self.joints[i]} must be within [{low:.6g}, {high:.6g}] "
                    f"under the computed_torque law, got {value:.10g}"
                )
        return complaints
