"""Differential IK on a 7-joint arm (Franka Panda): which QP solver, and the whole period's cost.

    python benchmarks/diffik.py [--problems N] [--rounds R] [--json]

Problems: the Panda of pybullet_data's URDF (Jacobians by Pinocchio) at random configurations
within its limits, split into well-conditioned (smallest singular value of the controlled rows
>= 0.05) and near-singular (< 0.01); all six rows, or the position rows only (orientation free);
twists of up to 0.6 m/s or rad/s a row, so that the limits often bind; the previous qdot what the
library itself answered after 0 to 40 periods of the same command from rest: ramping or steady.

Each problem is the QP velkin.robot.diffik.formulate builds (x = [s, z]). Every solver gets the
same ones, one solver through the whole batch at a time (its caches warm, as in a control loop),
taking turns round after round so that all see the same machine load. A solve fails where it
finds no solution to a problem one of them solved, leaves a bound by more than 1e-6, or ends with
s more than 1e-6 below the best s found. Then the library's whole period (Problem, SVD, QP, the
names) beside a plain damped-least-squares solve with numpy on the same inputs, in the same run.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pybullet_data
from stats import latency_summary, print_json, print_table

from velkin.robot import diffik
from velkin.robot.joint_bounds import JointLimits

Array = np.ndarray[Any, np.dtype[np.float64]]
QpSolver = Callable[[diffik.QuadraticProgram], "Array | None"]
PANDA_ACCELERATION = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])  # rad/s^2, Franka's
BIG = 1e20  # stands for inf where a solver wants finite bounds
TOLERANCE = 1e-9  # asked of every solver


def optional(name: str) -> Any:
    """A module the comparison uses but velkin does not need (None where it is missing)."""
    try:
        return importlib.import_module(name)
    except ImportError:
        return None


def panda() -> tuple[Callable[[Array], Array], JointLimits]:
    """The Panda's tool Jacobian (6x7, world-aligned, at panda_grasptarget) and its limits."""
    pin = importlib.import_module("pinocchio")
    full = pin.buildModelFromUrdf(str(Path(pybullet_data.getDataPath(), "franka_panda/panda.urdf")))
    fingers = [full.getJointId(f"panda_finger_joint{i}") for i in (1, 2)]
    model = pin.buildReducedModel(full, fingers, pin.neutral(full))
    data, frame = model.createData(), model.getFrameId("panda_grasptarget")

    def jacobian(q: Array) -> Array:
        pin.computeJointJacobians(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        return np.array(pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED))

    lower, upper = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
    velocity = np.array(model.velocityLimit)
    return jacobian, JointLimits(lower, upper, velocity, PANDA_ACCELERATION)


def problems(count: int, axes: tuple[str, ...], singular: bool, seed: int) -> list[diffik.Problem]:
    """`count` problems of one case (see the module's docstring)."""
    jacobian, limits = panda()
    rng, rows = np.random.default_rng(seed), [diffik.AXES.index(a) for a in axes]
    found: list[diffik.Problem] = []
    while len(found) < count:
        q = rng.uniform(limits.lower + 0.01, limits.upper - 0.01)
        j = jacobian(q)
        sigma_min = np.linalg.svd(j[rows], compute_uv=False)[-1]
        if (sigma_min < 0.01) != singular or 0.01 <= sigma_min < 0.05:
            continue
        twist, prev = rng.uniform(-0.6, 0.6, 6), np.zeros(7)
        for _ in range(rng.integers(0, 41)):  # the ramp from rest, up to steady motion
            prev = diffik.solve_qp(diffik.Problem(j, twist, axes, q, prev, 0.01, limits)).qdot
        found.append(diffik.Problem(j, twist, axes, q, prev, 0.01, limits))
    return found


def split(qp: diffik.QuadraticProgram) -> tuple[Array, Array, Array, Array, Array]:
    """x's bounds and the rows' (C, l, u with l <= C x <= u), finite where a solver wants it."""
    count = qp.hessian.shape[0]
    low, high = np.clip(qp.lower, -BIG, BIG), np.clip(qp.upper, -BIG, BIG)
    return low[:count], high[:count], qp.matrix, low[count:], high[count:]


def stacked(qp: diffik.QuadraticProgram) -> tuple[Array, Array, Array]:
    """Every bound as a row of the constraints, for solvers without bounds of their own."""
    x_low, x_high, matrix, low, high = split(qp)
    return np.vstack([np.eye(len(x_low)), matrix]), np.r_[x_low, low], np.r_[x_high, high]


def proxsuite_solver(module: Any) -> QpSolver:
    dense, solved = module.proxqp.dense, module.proxqp.QPSolverOutput.PROXQP_SOLVED

    def solve(qp: diffik.QuadraticProgram) -> Array | None:
        matrix, low, high = stacked(qp)
        options = {"eps_abs": TOLERANCE, "eps_rel": 0.0}
        result = dense.solve(qp.hessian, qp.linear, None, None, matrix, low, high, **options)
        return np.array(result.x) if result.info.status == solved else None

    return solve


def osqp_solver(module: Any, sparse: Any) -> QpSolver:
    def solve(qp: diffik.QuadraticProgram) -> Array | None:
        matrix, low, high = stacked(qp)
        solver, hessian = module.OSQP(), sparse.csc_matrix(np.triu(qp.hessian))
        options = {"eps_abs": TOLERANCE, "eps_rel": TOLERANCE, "polishing": True, "verbose": False}
        solver.setup(hessian, qp.linear, sparse.csc_matrix(matrix), low, high, **options)
        result = solver.solve()
        return np.array(result.x) if result.info.status_val in (1, 2) else None

    return solve


def qpsolvers_solver(module: Any, name: str) -> QpSolver:
    options = {
        "daqp": {"primal_tol": 1e-10},
        "proxqp": {"eps_abs": TOLERANCE, "eps_rel": 0.0},
        "osqp": {"eps_abs": TOLERANCE, "eps_rel": TOLERANCE, "polishing": True},
    }[name]

    def solve(qp: diffik.QuadraticProgram) -> Array | None:
        x_low, x_high, matrix, low, high = split(qp)
        g = np.vstack([matrix, -matrix])
        h = np.r_[high, -low]
        x = module.solve_qp(
            qp.hessian, qp.linear, g, h, lb=x_low, ub=x_high, solver=name, **options
        )
        return None if x is None else np.asarray(x, dtype=np.float64)

    return solve


def solvers() -> dict[str, QpSolver]:
    """Every solver to compare that is installed: directly, then through qpsolvers."""
    found: dict[str, QpSolver] = {"daqp (velkin's call)": diffik.solve_daqp}
    proxsuite, osqp, sparse = optional("proxsuite"), optional("osqp"), optional("scipy.sparse")
    if proxsuite is not None:
        found["proxsuite dense"] = proxsuite_solver(proxsuite)
    if osqp is not None and sparse is not None:
        found["osqp"] = osqp_solver(osqp, sparse)
    qpsolvers = optional("qpsolvers")
    for name in ("daqp", "proxqp", "osqp") if qpsolvers is not None else ():
        if name in qpsolvers.available_solvers:
            found[f"qpsolvers: {name}"] = qpsolvers_solver(qpsolvers, name)
    return found


def worst_violation(qp: diffik.QuadraticProgram, x: Array) -> float:
    values = np.r_[x, qp.matrix @ x]
    return float(max(np.max(qp.lower - values), np.max(values - qp.upper)))


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """OSQP's C code prints to the process's stdout whatever its settings say."""
    sys.stdout.flush()
    saved, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(null)
        os.close(saved)


def compare(cases: dict[str, list[diffik.Problem]], rounds: int) -> dict[str, Any]:
    """Per case and solver: median and p99 of a call (us), and its failures."""
    chosen, result = solvers(), {}
    for case, batch in cases.items():
        qps = [diffik.formulate(p) for p in batch]
        samples: dict[str, list[float]] = {name: [] for name in chosen}
        answers: dict[str, list[Array | None]] = {name: [] for name in chosen}
        order = list(chosen)
        with quiet_stdout():
            for round_index in range(rounds + 1):  # round 0 warms up and keeps the answers
                order = order[1:] + order[:1]  # each solver first in turn
                for name in order:  # a solver through the whole batch: its caches warm
                    for qp in qps:
                        started = time.perf_counter()
                        x = chosen[name](qp)
                        elapsed = time.perf_counter() - started
                        if round_index:
                            samples[name].append(elapsed)
                        else:
                            answers[name].append(x)
        result[case] = summarise(qps, samples, answers)
    return result


def summarise(
    qps: list[diffik.QuadraticProgram],
    samples: dict[str, list[float]],
    answers: dict[str, list[Array | None]],
) -> dict[str, Any]:
    failures, feasible = dict.fromkeys(samples, 0), 0
    for i, qp in enumerate(qps):
        good = [x for a in answers.values() if (x := a[i]) is not None]
        best = max((float(x[0]) for x in good if worst_violation(qp, x) <= 1e-6), default=None)
        feasible += best is not None
        for name in samples:
            x = answers[name][i]
            if x is None:
                failures[name] += best is not None
            else:
                ok = best is not None and worst_violation(qp, x) <= 1e-6 and x[0] >= best - 1e-6
                failures[name] += not ok
    summary: dict[str, Any] = {
        name: {**latency_summary(values), "failures": failures[name]}
        for name, values in samples.items()
    }
    return {"problems": len(qps), "feasible": feasible, "solvers": summary}


def dls_baseline(problem: diffik.Problem, damping: float = 0.01) -> Array:
    """Plain damped least squares with numpy on the same inputs: no limits, no names."""
    rows = [diffik.AXES.index(a) for a in problem.axes]
    jc, vc = problem.jacobian[rows], problem.twist[rows]
    gram = jc @ jc.T + damping * damping * np.eye(len(rows))
    return np.asarray(jc.T @ np.linalg.solve(gram, vc))


def rebuilt(p: diffik.Problem) -> diffik.Problem:
    """The Problem as a service builds it from a request, its checks included."""
    return diffik.Problem(p.jacobian, p.twist, p.axes, p.q, p.qdot_prev, p.dt_s, p.limits)


def whole_period(cases: dict[str, list[diffik.Problem]], rounds: int) -> dict[str, Any]:
    """The library's whole period, from the inputs to the named answer, beside the baseline."""
    runs: dict[str, Callable[[diffik.Problem], object]] = {
        "diffik.solve_qp (Problem + solve)": lambda p: diffik.solve_qp(rebuilt(p)),
        "diffik.solve_damped (Problem + solve)": lambda p: diffik.solve_damped(rebuilt(p)),
        "baseline: numpy DLS": dls_baseline,
    }
    result: dict[str, Any] = {}
    for case, batch in cases.items():
        samples: dict[str, list[float]] = {name: [] for name in runs}
        answers = [diffik.solve_qp(p).active for p in batch]
        off = sum(diffik.OFF_DIRECTION in active for active in answers)
        limited = sum(any(":" in name for name in active) for active in answers)
        for round_index in range(rounds + 1):
            for problem in batch:
                for name, run in runs.items():
                    started = time.perf_counter()
                    run(problem)
                    if round_index:
                        samples[name].append(time.perf_counter() - started)
        summary = {name: latency_summary(values) for name, values in samples.items()}
        counts = {"problems": len(batch), "limited": limited, "off_direction": off}
        result[case] = {**counts, "runs": summary}
    return result


def report(result: dict[str, Any]) -> None:
    for case, summary in result["solvers"].items():
        rows = []
        for name, s in summary["solvers"].items():
            figures = f"median {s['median_us']:6.1f} us, p99 {s['p99_us']:7.1f} us"
            rows.append((name, f"{figures}, failures {s['failures']}/{summary['problems']}"))
        print_table(f"QP solve, Panda {case} ({summary['feasible']} feasible)", rows)
    for case, summary in result["period"].items():
        rows = [
            (name, f"median {s['median_us']:6.1f} us, p99 {s['p99_us']:7.1f} us")
            for name, s in summary["runs"].items()
        ]
        counts = f"{summary['limited']} limited, {summary['off_direction']} off direction"
        print_table(
            f"Whole period, Panda {case} ({counts}; target: solve_qp median <= 100 us)", rows
        )


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--problems", type=int, default=300, help="per case (default: 300)")
    parser.add_argument("--rounds", type=int, default=5, help="timed rounds (default: 5)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args()
    cases: dict[str, list[diffik.Problem]] = {}
    for rows, axes in (("6 rows", diffik.AXES), ("3 rows", ("vx", "vy", "vz"))):
        for singular in (False, True):
            label = f"{rows}, {'near-singular' if singular else 'well-conditioned'}"
            cases[label] = problems(args.problems, axes, singular, seed=len(cases))
    result = {"solvers": compare(cases, args.rounds), "period": whole_period(cases, args.rounds)}
    if args.json:
        print_json(result)
    else:
        report(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
