"""The original's Part 2 on a running lockstep stack, as a user runs it (`velkin scenario part2`):
a joint-position reference per joint, the response every 0.01 s in a CSV read back here, the
plot, and the step figures; velkin's profile holds joint 3 to 0.1 mm where the original sagged."""

from __future__ import annotations

import csv
import functools
import math
from pathlib import Path

import matplotlib.image
import numpy as np
from stacks import run_scenario_json

from velkin.controller.profiles import Profile, original_profile, velkin_profile
from velkin.recording.mcap_io import Run
from velkin.robot.model import load_robot
from velkin.scenarios.local_loop import control_loop
from velkin.scenarios.part2_joint_steps import references
from velkin.scenarios.resim import position_steps
from velkin.stack.up import UpConfig

HOLD_S = 4.0  # the last second of each step within 0.1 mm (it is 0.0000 at 10 s)
CLI_HOLD_S = 2.0  # the command line's run: its files and figures, not the hold's precision
HOME = (0.0, math.pi / 2, 1.0)


def test_part2_steps_every_joint_and_leaves_its_response(
    lockstep_stack: UpConfig, tmp_path: Path
) -> None:
    figures = run_scenario_json(
        lockstep_stack, "part2", "--hold-s", str(CLI_HOLD_S), "--output-dir", str(tmp_path)
    )
    model = load_robot()
    steps = figures["steps"]
    assert [s["joint"] for s in steps] == model.joint_names
    wanted = references(model, HOME)
    for k, step in enumerate(steps):
        assert step["target"] == wanted[k][k]
        assert abs(step["target"] - step["start"]) > 0.1  # each reference moves its joint
        assert 0.0 < step["rise_s"] < step["settling_s"] < CLI_HOLD_S
        assert step["overshoot_percent"] < 5.0
    assert steps[2]["unit"] == "m"
    assert steps[2]["steady_state_error"] <= 0.05  # under 10 % of the 0.525 m step after 2 s
    with (tmp_path / "part2.csv").open() as stream:
        rows = list(csv.reader(stream))
    assert rows[0] == ["time_s", "joint1_reference_rad", "joint1_rad", "joint2_reference_rad",
                       "joint2_rad", "joint3_reference_m", "joint3_m"]  # fmt: skip
    table = np.array(rows[1:], dtype=float)
    assert np.allclose(np.diff(table[:, 0]), 0.01)
    assert table[-1, 0] >= 3 * CLI_HOLD_S
    np.testing.assert_allclose(table[-1, 1::2], wanted[-1])  # the last reference in force
    np.testing.assert_allclose(table[-1, 2::2], wanted[-1], atol=2e-2)  # and nearly reached
    image = matplotlib.image.imread(tmp_path / "part2_positions.png")
    assert image.shape[0] >= 3 * 286


def _part2_run(profile: Profile) -> Run:
    """Part 2's references on the real core and simulator in this process, 4 s each."""
    model = load_robot()
    with control_loop(profile) as loop:
        loop.run(0.5)
        core = loop.core
        for k, reference in enumerate(references(model, HOME)):
            core.submit(functools.partial(core.set_command, "joint_position", reference, None))
            loop.run(HOLD_S)
            assert loop.core.command_id == k + 1
        return Run(namespace="part2", states=loop.states, references=loop.references)


def test_the_original_sags_on_joint_3_where_velkin_holds_it() -> None:
    """The same references side by side (what `velkin resim --profile original` prints for a
    Part 2 recording): velkin's joint 3 within 0.1 mm, the original's PD about 2 cm short."""
    model = load_robot()
    runs = {"velkin": _part2_run(velkin_profile()), "original": _part2_run(original_profile())}
    rows = {name: dict(position_steps(r.states, r.references, model)) for name, r in runs.items()}
    key = "step 3: joint3 rise / overshoot / settling / error"
    error_mm = {name: float(found[key].split(" / ")[-1].split()[0]) for name, found in rows.items()}
    assert error_mm["velkin"] <= 0.1
    assert 10.0 < error_mm["original"] < 30.0
