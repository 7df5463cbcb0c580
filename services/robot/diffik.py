"""Differential inverse kinematics of any serial arm, one control period at a time.

From the 6xN Jacobian at q and a twist on the rows the caller names (the others are free): joint
velocities for the next period, within every joint's position, velocity and acceleration limits,
that move the tool ALONG the commanded direction, scaled by s in [0, 1] where it cannot be met,
never bent. As Drake's DifferentialInverseKinematics and mink, with the direction held by
construction rather than to a solver's tolerance:

    qdot = s p + Z z    p: least-squares joint velocity of the twist (damped near singular)
                        Z: orthonormal basis of the controlled rows' null space
    minimise |v_r|^2 (1 - s)^2 + w |z - Z^T k (q_posture - q)|^2 + e |z|^2,   v_r = J_c p
    subject to lower <= s p + Z z <= upper, 0 <= s <= cap

so J_c qdot = s v_r whatever s and z (the residual s v_c - J_c qdot: the least-squares and damped
part). Below the singular threshold cap slows the joints along each near-singular direction with
its singular value: the arm comes to rest at a singularity rather than braking too late. Where no
s, z meet the bounds (a sharp turn, or a stop from speed, under acceleration limits) the direction
gives way as little as they allow ("off_direction"). benchmarks/diffik.py chose DAQP.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

import daqp
import numpy as np
from numpy.typing import NDArray

from velkin.robot.elementwise import SINGULAR_MANIPULABILITY, Singular
from velkin.robot.joint_bounds import ACTIVE_TOLERANCE, JointLimits, active_limits, velocity_bounds
from velkin.robot.svd import full_svd

Array = NDArray[np.float64]
__all__ = [
    "AXES",
    "OFF_DIRECTION",
    "SCALED",
    "SINGULAR",
    "SOLVERS",
    "Posture",
    "Problem",
    "QuadraticProgram",
    "Solution",
    "formulate",
    "solve_damped",
    "solve_daqp",
    "solve_exact",
    "solve_qp",
]
#: The Jacobian's rows, in order: velkin.schemas.kinematics.TWIST_AXES's copy (tied by a test).
AXES = ("vx", "vy", "vz", "wx", "wy", "wz")
#: As velkin.schemas.controller.LIMITERS names them (a copy: robot/ imports no schemas;
#: tests/unit/schemas/test_shared_facts.py ties them).
SCALED, SINGULAR, OFF_DIRECTION = "scaling", "singularity", "off_direction"
#: Singular values below this share of the largest (or of 1) are null: those directions are free.
RANK_TOLERANCE = 1e-10
#: Where the direction must give way: the weight of speed against |twist off the direction|^2.
SPEED_WEIGHT = 1e-4
#: DAQP's defaults let an inactive bound slip by 1e-6, and drop any row with A H^-1 A^T below
#: 1e-11 (a joint that barely moves along p) however far it is broken.
_DAQP_OPTIONS = {"primal_tol": 1e-10, "zero_tol": 1e-20}


@dataclass(frozen=True)
class Posture:
    """A configuration to drift toward in the null space: qdot asked = gain (q - q_now)."""

    q: Array
    weight: float = 1e-4  # w, like e: small, so that speed along the command comes first
    gain_per_s: float = 1.0


@functools.lru_cache(maxsize=256)
def _axes_in_order(axes: tuple[str, ...]) -> tuple[str, ...]:
    """The rows named, in AXES order; ValueError for none or one that is not a row."""
    wanted = set(axes)
    if not wanted or not wanted <= set(AXES):
        raise ValueError(f"axes must be a non-empty subset of {AXES}, got {sorted(wanted)}")
    return tuple(a for a in AXES if a in wanted)


@dataclass(frozen=True)
class Problem:
    """One period's inputs; arrays are taken as float64, N = len(limits.names)."""

    jacobian: Array  # (6, N), rows AXES, at q
    twist: Array  # (6,) m/s and rad/s; rows left out of `axes` are free and ignored
    axes: Iterable[str]  # the rows to follow (kept as a tuple in AXES order)
    q: Array
    qdot_prev: Array  # the previous period's qdot, for the acceleration limits
    dt_s: float
    limits: JointLimits
    damping: float = 1e-3  # the largest damped-least-squares damping (the Jacobian's units)
    posture: Posture | None = None
    singular_threshold: float = 0.05  # singular values below it slow, are damped, are named
    nullspace_damping: float = 1e-3  # e (m^2/rad^2): null-space motion only where speed gains
    #: a jerk-limited ramp takes the step on (joint_bounds.velocity_bounds): None, it is bounded
    ramp_lead_s: Array | None = None

    def __post_init__(self) -> None:
        count, values = len(self.limits.names), []
        shapes = (
            ("jacobian", (6, count)),
            ("twist", (6,)),
            ("q", (count,)),
            ("qdot_prev", (count,)),
        )
        for name, shape in shapes:
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {value.shape}")
            values.append(value.ravel())
            object.__setattr__(self, name, value)
        # inf or nan anywhere makes the sum so (one sum: numpy's cost is per call, every period)
        total = float(np.add.reduce(np.concatenate(values)))
        object.__setattr__(self, "axes", _axes_in_order(tuple(self.axes)))
        positive = min(self.dt_s, self.singular_threshold) > 0.0 and self.damping >= 0.0
        if not (math.isfinite(total) and positive):
            raise ValueError("arrays must be finite, dt_s, singular_threshold > 0, damping >= 0")


@dataclass(frozen=True)
class Solution:
    """qdot (N,), the scale s of the twist, residual s v_c - J_c qdot on `axes`, active names."""

    qdot: Array
    scale: float
    residual: Array
    axes: tuple[str, ...]
    active: tuple[str, ...]
    singular_values: Array  # of the controlled rows, largest first (the solver's own SVD)
    #: the largest scale the singular directions allow (1 away from them): what a ramp heads to
    scale_cap: float = 1.0

    @property
    def min_singular_value(self) -> float:
        """Of the controlled rows; ~0 where their rank is lost."""
        return float(self.singular_values[-1])


class QuadraticProgram(NamedTuple):
    """minimise x^T H x / 2 + f^T x subject to lower <= (x, A x) <= upper: the first len(x)
    bounds are x's own, as DAQP takes them."""

    hessian: Array
    linear: Array
    matrix: Array
    lower: Array
    upper: Array


class _Inversion(NamedTuple):
    jc: Array  # the controlled rows of J
    vc: Array  # the controlled rows of the twist
    particular: Array  # p: J_c p is the reachable (least-squares, damped) part of v_c
    reachable: Array  # J_c p
    null: Array  # (N, N - rank) orthonormal, J_c null = 0; (N, 0) where unused
    sigma: Array  # the controlled rows' singular values, largest first
    scale_cap: float

    @property
    def sigma_min(self) -> float:
        return float(self.sigma[-1])


def _invert(p: Problem, damping: float, threshold: float, *, null_space: bool) -> _Inversion:
    """The SVD of the controlled rows; singular values below `threshold` are damped, by up to
    `damping` at 0, and cap the scale (threshold = inf: plain DLS everywhere, and no cap)."""
    jc, vc = p.jacobian, p.twist
    if len(tuple(p.axes)) < len(AXES):
        rows = [AXES.index(a) for a in p.axes]
        jc, vc = jc[rows], vc[rows]
    u, sigma, vt = full_svd(jc)  # full V: its last rows span the null space
    sigma_min, tiny = float(sigma[-1]), RANK_TOLERANCE * max(float(sigma[0]), 1.0)
    rank = sigma.size if sigma_min > tiny else int(np.count_nonzero(sigma > tiny))
    kept, cap = sigma[:rank], 1.0
    coefficients = u[:, :rank].T @ vc / kept  # p's speed along each right singular vector
    if sigma_min < threshold:  # damped
        fade = np.maximum(1.0 - (kept / threshold) ** 2, 0.0)
        coefficients *= kept * kept / (kept * kept + damping**2 * fade)
    if sigma_min < threshold < math.inf:  # at most the slowest limit times sigma / threshold
        near = (kept < threshold) & (coefficients != 0.0)
        with np.errstate(over="ignore"):  # a vanishing coefficient's ratio is inf: no cap
            ratio = kept[near] / (threshold * np.abs(coefficients[near]))
        cap = min(1.0, float(p.limits.velocity.min()) * float(ratio.min(initial=1.0)))
    null = vt[rank:].T if null_space else np.zeros((jc.shape[1], 0))
    reachable = u[:, :rank] @ (kept * coefficients)
    return _Inversion(jc, vc, vt[:rank].T @ coefficients, reachable, null, sigma, cap)


def _bounds(p: Problem) -> tuple[Array, Array, Array, Array]:
    return velocity_bounds(p.limits, p.q, p.qdot_prev, p.dt_s, p.ramp_lead_s)


def _posture(p: Problem, inv: _Inversion) -> tuple[float, Array]:
    """The posture's weight w, and the null-space velocity it asks for, Z^T k (q_posture - q)."""
    if p.posture is None:
        return 0.0, np.zeros(inv.null.shape[1])
    return p.posture.weight, inv.null.T @ (p.posture.gain_per_s * (p.posture.q - p.q))


def _direction_qp(p: Problem, inv: _Inversion, lower: Array, upper: Array) -> QuadraticProgram:
    """Divided through by |v_r|^2, so that (1 - s)^2 weighs 1 and z's weights scale with it."""
    (weight, goal), free = _posture(p, inv), inv.null.shape[1]
    per_speed = 1.0 / max(float(inv.reachable @ inv.reachable), 1e-12)  # finite for a zero twist
    hessian = np.full(free + 1, 2.0 * per_speed * (weight + p.nullspace_damping))
    hessian[0], unbounded = 2.0, np.full(free, np.inf)
    linear = np.concatenate(([-2.0], -2.0 * per_speed * weight * goal))
    lower = np.concatenate(([0.0], -unbounded, lower))
    upper = np.concatenate(([inv.scale_cap], unbounded, upper))
    matrix = np.concatenate((inv.particular[:, None], inv.null), axis=1)
    return QuadraticProgram(np.diag(hessian), linear, matrix, lower, upper)


def formulate(problem: Problem) -> QuadraticProgram:
    """The QP solve_qp hands its solver (x = [s, z]): for the benchmark and other solvers."""
    inv = _invert(problem, problem.damping, problem.singular_threshold, null_space=True)
    return _direction_qp(problem, inv, *_bounds(problem)[:2])


def solve_daqp(qp: QuadraticProgram) -> Array | None:
    """DAQP's solution, or None where it finds none within ACTIVE_TOLERANCE of every bound."""
    sense = np.zeros(qp.lower.size, dtype=np.int32)  # every constraint an inequality
    x, _, exitflag, _ = daqp.solve(
        qp.hessian, qp.linear, qp.matrix, qp.upper, qp.lower, sense, **_DAQP_OPTIONS
    )
    values = np.concatenate((x, qp.matrix @ x))
    held = float(np.maximum(qp.lower - values, values - qp.upper).max()) <= ACTIVE_TOLERANCE
    return np.asarray(x, dtype=np.float64) if exitflag in (1, 2) and held else None


def _nearest_direction(p: Problem, inv: _Inversion, lower: Array, upper: Array) -> Array:
    """x = [qdot, s] within the bounds whose twist is nearest the ray s v_r: the direction gives
    way as little as it can, then speed (weighing SPEED_WEIGHT) comes back."""
    count, jc, target = inv.jc.shape[1], inv.jc, inv.reachable
    size, damping = float(target @ target), p.nullspace_damping
    cross, corner = -(jc.T @ target)[:, None], np.array([[size * (1.0 + SPEED_WEIGHT) + damping]])
    hessian = np.block([[jc.T @ jc + damping * np.eye(count), cross], [cross.T, corner]])
    linear = np.append(np.zeros(count), -size * SPEED_WEIGHT)
    low, high = np.append(lower, 0.0), np.append(upper, inv.scale_cap)  # bounds only
    x = solve_daqp(QuadraticProgram(2 * hessian, 2 * linear, np.zeros((0, count + 1)), low, high))
    return np.append(np.minimum(np.maximum(0.0, lower), upper), 0.0) if x is None else x


def _solve(p: Problem, inv: _Inversion) -> Solution:
    lower, upper, own_lower, own_upper = _bounds(p)
    weight, goal = _posture(p, inv)  # first the QP's optimum were no bound met: often it is that
    scale, drift = inv.scale_cap, weight / (weight + p.nullspace_damping) * goal
    qdot = inv.particular * scale + inv.null @ drift
    active: list[str] = []
    if ((qdot < lower) | (qdot > upper)).any():
        x = solve_daqp(_direction_qp(p, inv, lower, upper))
        if x is not None:
            scale = inv.scale_cap if x[0] > inv.scale_cap - 1e-12 else max(float(x[0]), 0.0)
            qdot = inv.particular * scale + inv.null @ x[1:]
        else:
            x = _nearest_direction(p, inv, lower, upper)
            scale, qdot = min(max(float(x[-1]), 0.0), 1.0), x[:-1]
            active.append(OFF_DIRECTION)
    active += active_limits(qdot, own_lower, own_upper, p.limits.names)
    if scale < 1.0 - ACTIVE_TOLERANCE and inv.reachable.any():
        active.append(SCALED)
    if inv.sigma_min < p.singular_threshold:
        active.append(SINGULAR)
    residual = scale * inv.vc - inv.jc @ qdot
    return Solution(qdot, scale, residual, tuple(p.axes), tuple(active), inv.sigma, inv.scale_cap)


def solve_qp(problem: Problem) -> Solution:
    """The largest scale along the command, by the null space if need be, then the posture."""
    inv = _invert(problem, problem.damping, problem.singular_threshold, null_space=True)
    return _solve(problem, inv)


def solve_damped(problem: Problem) -> Solution:
    """Damped least squares, qdot = J_c^T (J_c J_c^T + l^2 I)^-1 v_c with l = problem.damping
    everywhere, scaled along itself into the limits (no null-space motion)."""
    return _solve(problem, _invert(problem, problem.damping, np.inf, null_space=False))


def solve_exact(problem: Problem) -> Solution:
    """J_c^-1 v_c for square controlled rows, scaled along itself into the limits; raises
    Singular where J_c is singular and ValueError where it is not square."""
    rows, count = len(tuple(problem.axes)), len(problem.limits.names)
    if rows != count:
        raise ValueError(f"exact inversion needs a row per joint: {rows} rows, {count} joints")
    inv = _invert(problem, 0.0, np.inf, null_space=False)
    if inv.sigma_min < SINGULAR_MANIPULABILITY:
        raise Singular(f"the controlled rows are singular (sigma_min {inv.sigma_min:.3g})")
    return _solve(problem, inv)


#: What a service offers as its methods: "exact" | "damped" | "qp".
SOLVERS = {"exact": solve_exact, "damped": solve_damped, "qp": solve_qp}
