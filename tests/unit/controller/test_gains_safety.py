"""Gains that would make the arm unsafe are refused, whatever the profile; stop always stops.

The bounds come from the URDF (velkin.controller.profiles.GainBounds); tests print what they
measured (-s). A realtime loop answers a state a period or two late: `run_delayed` plays that
back in lockstep, so that the runaway ki = 1e6 showed on a realtime stack shows here too.
"""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Iterator
from dataclasses import replace

import msgspec
import numpy as np
import pytest
from absurd_gains import REPRODUCTIONS

from velkin.controller import service as controller_service
from velkin.controller.gain_bounds import BUDGETS, GainBounds, joint_samples
from velkin.controller.gains import Gains
from velkin.controller.handlers import ControllerHandlers
from velkin.controller.pid_law import low_pass_alpha
from velkin.controller.profiles import (
    DEFAULT_ACCELERATION_LIMITS,
    Profile,
    original_profile,
    velkin_profile,
)
from velkin.robot.catalog import load_model
from velkin.robot.kinematics import default_kinematics
from velkin.robot.rigid_body import RigidBody
from velkin.scenarios.local_loop import Loop, control_loop
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.transport.rpc import ServiceError

K = default_kinematics()
MODEL = K.model


def bounds_of(profile: Profile) -> GainBounds:
    with RigidBody() as dynamics:
        return GainBounds.derive(profile, MODEL, dynamics, DEFAULT_ACCELERATION_LIMITS)


def budget_used(bounds: GainBounds, name: str, gains: Gains, group: tuple[int, ...]) -> float:
    weights, values = bounds.weights(name), getattr(gains, name)
    return float(sum(weights[j] * values[j] for j in group))


def run_delayed(loop: Loop, seconds: float, delay: int) -> None:
    """Run `loop` with each command applied `delay` periods after the state it answers."""
    pending: list[sim.EffortCommand | sim.DriveCommand] = []
    for _ in range(round(seconds / loop.simulator.config.period_s)):
        state = loop.simulator.state
        pending.append(loop.core.update(state)[0])
        late = pending[max(len(pending) - 1 - delay, 0)]
        if isinstance(late, sim.DriveCommand):  # its reference moved on meanwhile, as drives do
            lag_s = (state.seq - late.seq) * loop.simulator.config.period_s
            rates = late.qdd_ref or [0.0] * len(late.qd_ref)
            q_ref = [
                q + v * lag_s + 0.5 * a * lag_s**2
                for q, v, a in zip(late.q_ref, late.qd_ref, rates, strict=True)
            ]
            qd_ref = [v + a * lag_s for v, a in zip(late.qd_ref, rates, strict=True)]
            late = msgspec.structs.replace(late, q_ref=q_ref, qd_ref=qd_ref)
        loop.simulator.on_command(msgspec.structs.replace(late, seq=state.seq))


def test_the_bounds_for_rrbot_and_both_profiles_defaults_inside_them() -> None:
    velkin, original = bounds_of(velkin_profile()), bounds_of(original_profile())
    inertia = velkin.inertia
    print(f"\n{inertia}")
    assert inertia.groups == ((0, 1), (2,)), "joint 3 (vertical) is decoupled from 1 and 2"
    assert inertia.lightest == pytest.approx((0.5848, 0.1298, 1.0), abs=1e-4)
    assert inertia.heaviest == pytest.approx((5.805, 1.2883, 1.0), abs=1e-3)
    assert inertia.gravity[2] == pytest.approx(9.81, abs=1e-3)
    assert velkin.violations(velkin_profile().gains) == []
    assert original.violations(original_profile().gains) == []
    gains = velkin_profile().gains
    for name in BUDGETS:
        assert budget_used(velkin, name, gains, (0, 1)) <= BUDGETS[name], "inside the rule itself"
    used = budget_used(original, "kp", original_profile().gains, (0, 1))
    print(f"the original's kp use {used:.2f} of the 0.5 budget at 100 Hz")
    assert used > 2.0, "it is let in as the original's own gains, not as stable ones"
    assert velkin.range_of("kp", gains, 2) == pytest.approx((2.0, 500.0), abs=1e-3), "m / 0.5 s"
    assert velkin.range_of("saturation", gains, 2) == pytest.approx((11.81, 50.0), abs=1e-3)
    assert velkin.range_of("deadband", gains, 0) == pytest.approx((0.0, 0.04))


@pytest.mark.parametrize(("change", "complaint"), REPRODUCTIONS)
def test_absurd_gains_are_refused_with_the_allowed_range_and_change_nothing(
    change: dict[str, list[float]], complaint: str
) -> None:
    with control_loop() as loop:
        handlers = ControllerHandlers(loop.core)
        before = loop.core.gains
        with pytest.raises(ServiceError) as refused:
            handlers.gains(control.GainsRequest(**change))  # type: ignore[arg-type]
        print(f"\n{refused.value}")
        assert complaint in str(refused.value)
        assert loop.core.gains == before


def test_gains_inside_the_bounds_are_taken_and_unsafe_ones_given_at_start_refused() -> None:
    with control_loop(original_profile()) as loop:
        handlers = ControllerHandlers(loop.core)
        reply = handlers.gains(control.GainsRequest(kp=[40.0, 10.0, 10.0], ki=[0.0, 0.0, 50.0]))
        assert reply.kp == [40.0, 10.0, 10.0]
        reply = handlers.gains(control.GainsRequest(kp=[50.0, 20.0, 10.0], ki=[0.0, 0.0, 0.0]))
        as_it_was = ([50.0, 20.0, 10.0], [0.02] * 3, [20.0] * 3)
        assert (reply.kp, reply.deadband, reply.saturation) == as_it_was, "the original's own"
        loop.core.gains = loop.core.gains.with_values(ki=[1e6] * 3)  # as `--ki` would set them
        with pytest.raises(ValueError, match="unsafe gains for this robot: ki for joint1"):
            ControllerHandlers(loop.core)


def loop_matrix(mass: np.ndarray, gains: Gains, dt_s: float, delay: int) -> np.ndarray:
    """One period of the linearized loop (law.pid_step on the URDF's M, damping 0.7, physics in
    1 ms steps, the effort applied `delay` periods late). State: v, integral, filtered rate,
    previous v, then the efforts in flight; integrals of joints with ki = 0 left out."""
    n, eye, zero = 3, np.eye(3), np.zeros((3, 3))
    step = eye - 0.001 * np.linalg.solve(mass, 0.7 * eye)  # one physics step, damping only
    powers = [np.linalg.matrix_power(step, j) for j in range(round(dt_s / 0.001) + 1)]
    phi, gamma = powers[-1], sum(powers[:-1]) @ (0.001 * np.linalg.inv(mass))
    alpha = low_pass_alpha(gains.derivative_cutoff_hz, dt_s)
    kp, ki, kd = (np.diag(getattr(gains, name)) for name in ("kp", "ki", "kd"))
    blocks = 4 + delay

    def row(*parts: tuple[int, np.ndarray]) -> np.ndarray:
        cells = [zero] * blocks
        for k, m in parts:
            cells[k] = cells[k] + m
        return np.hstack(cells)

    rate = row((0, alpha / dt_s * eye), (2, (1 - alpha) * eye), (3, -alpha / dt_s * eye))
    integral = row((0, -dt_s * eye), (1, eye))
    effort = row((0, -kp)) + ki @ integral - kd @ rate
    applied = effort if delay == 0 else row((blocks - 1, eye))
    rows = [row((0, phi)) + gamma @ applied, integral, rate, row((0, eye))]
    if delay:
        rows += [effort, *(row((4 + j, eye)) for j in range(delay - 1))]
    matrix = np.vstack(rows)
    keep = [i for i in range(matrix.shape[0]) if not (n <= i < 2 * n and ki[i - n, i - n] == 0)]
    return matrix[np.ix_(keep, keep)]


def vertices(bounds: GainBounds, gains: Gains) -> Iterator[Gains]:
    """Gains at the corners of the bounds: each budget spent on joint 1, on joint 2 or shared
    half and half, joint 3 at its own limit, ki at its largest for that kp."""
    for kp_split, kd_split in itertools.product((0.0, 0.5, 1.0), (None, 0.0, 0.5, 1.0)):
        kp = at_split(bounds, "kp", kp_split)
        kd = (0.0, 0.0, 0.0) if kd_split is None else at_split(bounds, "kd", kd_split)
        with_kp = replace(gains, kp=kp, kd=kd, ki=(0.0, 0.0, 0.0))
        yield with_kp
        ki = at_split(bounds, "ki", kp_split)
        damped = [min(k, p**2 / m) for k, p, m in zip(ki, kp, bounds.inertia.heaviest, strict=True)]
        yield replace(with_kp, ki=tuple(damped))


def at_split(bounds: GainBounds, name: str, share_of_joint1: float) -> tuple[float, float, float]:
    """Joints 1 and 2 at their least, the rest of their budget spent share_of_joint1 on joint 1
    and the remainder on joint 2; joint 3 at its own limit."""
    weights = bounds.weights(name)
    low = [bounds.range_of(name, bounds.defaults, i)[0] for i in (0, 1)]
    left = BUDGETS[name] - weights[0] * low[0] - weights[1] * low[1]
    shares = (share_of_joint1, 1.0 - share_of_joint1)
    joint1, joint2 = (low[j] + shares[j] * left / weights[j] for j in (0, 1))
    return joint1, joint2, BUDGETS[name] / weights[2]


@pytest.mark.parametrize("profile", [velkin_profile(), original_profile()], ids=lambda p: p.name)
def test_the_linearized_loop_is_stable_at_every_vertex_of_the_bounds(profile: Profile) -> None:
    bounds = bounds_of(profile)
    dt_s = 1.0 / profile.rate_hz
    with RigidBody() as dynamics:
        sampled = [dynamics.mass_matrix(q) for q in joint_samples(MODEL)]
    masses = {np.round(m, 9).tobytes(): m for m in sampled}
    worst = 0.0
    for gains, delay in itertools.product(vertices(bounds, profile.gains), (0, 1, 2)):
        assert bounds.violations(gains) == [] or profile.name == "original"
        for mass in masses.values():
            radius = float(max(abs(np.linalg.eigvals(loop_matrix(mass, gains, dt_s, delay)))))
            worst = max(worst, radius)
            assert radius < 1.0, f"{gains} with {delay} periods of delay at M = {mass.tolist()}"
    print(f"\n{profile.name}: worst spectral radius {worst:.6f} over {len(masses)} distinct M(q)")


def delayed_run(gains: Gains) -> tuple[float, float, float]:
    """Moving at vy = 0.2, these gains, then stop, two periods late: the fastest tool speed
    (m/s), the fastest joint at the end (rad/s, m/s) and the lowest joint 3 (m)."""
    with control_loop() as loop:
        loop.core.set_command("end_effector_velocity", (0.0, 0.2, 0.0), None)
        run_delayed(loop, 0.5, 2)
        loop.core.gains = gains
        run_delayed(loop, 0.5, 2)
        loop.core.set_command("stop", (0.0, 0.0, 0.0), None)
        run_delayed(loop, 1.0, 2)
        end = max(abs(v) for v in loop.simulator.state.velocity)
        tool = [np.linalg.norm(K.forward_velocity(s.position, s.velocity)[:3]) for s in loop.states]
        return float(max(tool)), end, min(s.position[2] for s in loop.states)


def test_gains_at_the_bounds_keep_the_arm_stable_with_two_periods_of_delay() -> None:
    defaults = velkin_profile().gains
    for gains in list(vertices(bounds_of(velkin_profile()), defaults))[::3]:
        fastest, end, lowest = delayed_run(gains)
        assert fastest < 0.25, f"{gains}: the tool reached {fastest} m/s"
        assert end < 1e-3, f"{gains}: still moving at {end} after stop"
        assert lowest > 0.99, f"{gains}: joint 3 fell to {lowest} m"
    fastest, end, lowest = delayed_run(defaults.with_values(ki=[1e6] * 3))
    print(f"\nki = 1e6 forced past the bounds: tool {fastest:.2f} m/s, joint 3 at {lowest:.2f} m")
    assert fastest > 0.25, "what the bounds refuse does run away"
    assert lowest < 0.9, "and lets joint 3 fall"


@pytest.mark.parametrize(
    "change",
    [
        {"deadband": [0.04, 0.04, 0.2]},
        {"saturation": [5.81, 2.58, 11.82]},
        {"deadband": [0.04, 0.04, 0.2], "saturation": [5.81, 2.58, 11.82], "kd": [0.29, 0, 0.5]},
        {"feedforward": False},  # the gravity term stays: joint 3 fell to its stop before
    ],
)
def test_stop_brings_the_arm_to_rest_whatever_gains_are_in_force(
    change: dict[str, list[float] | bool],
) -> None:
    with control_loop() as loop:
        handlers = ControllerHandlers(loop.core)
        loop.core.set_command("joint_velocity", (0.5, -0.5, 0.3), None)
        loop.run(1.0)
        handlers.gains(control.GainsRequest(**change))  # type: ignore[arg-type]
        loop.core.set_command("stop", (0.0, 0.0, 0.0), None)
        loop.run(1.5)
        speed = max(abs(v) for v in loop.simulator.state.velocity)
        q3 = loop.simulator.state.position[2]
        loop.run(1.0)
        drift_mm = 1e3 * abs(loop.simulator.state.position[2] - q3)
        lowest = min(s.position[2] for s in loop.states)
        last = loop.efforts[-1]
        assert isinstance(last, sim.DriveCommand), "drive commands"
        assert min(last.kd) > 0, "a realtime simulator's drives hold it too"
    print(f"\n{change}: |qdot| {speed:.2e} after 1.5 s of stop, then joint 3 moved {drift_mm} mm")
    assert speed < 1e-4
    assert drift_mm < 0.1
    assert lowest > 0.99, "joint 3 never sagged"


@pytest.mark.parametrize("flag", ["--kp", "--ki", "--kd", "--saturation", "--deadband"])
def test_a_gain_flag_of_the_wrong_length_is_one_line_naming_the_joints(flag: str) -> None:
    """`velkin controller --kp 1,2` on a 3-joint arm: a ValueError the CLI prints in one line
    (it had crashed the gain bounds' check with an IndexError); one value is for every joint."""
    model = load_model("rrbot")
    parser = argparse.ArgumentParser()
    controller_service.add_arguments(parser)
    short = parser.parse_args([flag, "1,2"])
    with pytest.raises(ValueError, match=r"2 .* values for 3 joints \(joint1, joint2, joint3\)"):
        controller_service.profile_from_args(short, model)
    one = controller_service.profile_from_args(parser.parse_args([flag, "0.01"]), model)
    name = flag.removeprefix("--")
    assert getattr(one.gains, name) == (0.01, 0.01, 0.01)
