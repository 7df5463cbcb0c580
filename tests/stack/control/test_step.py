"""The tuning bench: each reference of the PID profiles says what its effort was made of (the
terms add up to it), and `velkin scenario step` steps one joint on a running lockstep stack and
prints the step's figures with a plot of the response over those terms."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.image
import pytest
from stacks import run_scenario_json, run_velkin, stack_flags

from velkin.scenarios.local_loop import control_loop
from velkin.stack.up import UpConfig


def test_the_pid_terms_add_up_to_the_effort() -> None:
    with control_loop() as loop:
        loop.core.set_command("joint_velocity", (0.3, -0.2, 0.05), None)
        loop.run(0.3)
        references = loop.references
    assert all(r.terms is not None for r in references)
    moving = references[5:]
    for reference in moving:
        terms = reference.terms
        assert terms is not None
        for k, effort in enumerate(reference.effort):
            total = terms.p[k] + terms.i[k] + terms.d[k] + terms.feedforward[k]
            assert effort == pytest.approx(total, abs=1e-9)  # inside the saturation
    assert any(abs(r.terms.d[0]) > 1e-6 for r in moving if r.terms)  # kd 0.15 on joint 1: seen
    assert any(abs(r.terms.p[2]) > 1e-6 for r in moving if r.terms)


def test_velkin_scenario_step_steps_one_joint_and_leaves_its_plot(
    lockstep_stack: UpConfig, tmp_path: Path
) -> None:
    figures = run_scenario_json(
        lockstep_stack, "step", "--joint", "joint3", "--amplitude", "0.1", "--hold-s", "3",
        "--output-dir", str(tmp_path),
    )  # fmt: skip
    assert figures["joint"] == "joint3"
    assert figures["unit"] == "m"
    assert figures["target"] == pytest.approx(1.1)  # rrbot's home 1.0, plus the step
    assert 0.0 < figures["rise_s"] < figures["settling_s"] < 3.0
    assert figures["steady_state_error"] < 1e-3
    assert math.isfinite(figures["overshoot_percent"])
    assert matplotlib.image.imread(tmp_path / "step.png").shape[0] > 500
    wrong = run_velkin("scenario", "step", "--joint", "joint9", *stack_flags(lockstep_stack))
    assert wrong.returncode != 0
    assert "joint9" in wrong.stderr
