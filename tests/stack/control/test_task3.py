"""The original's Task 3 over real processes in lockstep: velkin's figures and the original's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from readme_tables import drift
from stacks import start_up_stack

from velkin.scenarios.tables import columns
from velkin.scenarios.task3_figures import ScenarioConfig, Task3Figures
from velkin.scenarios.task3_scenario import run_task3
from velkin.transport.session import ZenohOptions, open_session


def run_on_new_stack(tmp_path: Path, profile: str, config: ScenarioConfig) -> Task3Figures:
    stack, up = start_up_stack(tmp_path, profile=profile)
    with (
        stack,
        open_session(ZenohOptions(namespace=up.namespace, connect=up.options.connect)) as session,
    ):
        figures = run_task3(session, up.namespace, config)
    print(f"\n{figures.table()}")
    (tmp_path / f"task3_{profile}.json").write_text(json.dumps(figures.__dict__, indent=2))
    return figures


UNTIMED = ("profile", "window (simulation s)", "joint states (seq gaps)")
UNSETTLED = ("final manipulability", "status singular / limiters")


@pytest.fixture(scope="module")
def velkin_figures(tmp_path_factory: pytest.TempPathFactory) -> Task3Figures:
    return run_on_new_stack(tmp_path_factory.mktemp("velkin"), "velkin", ScenarioConfig())


@pytest.fixture(scope="module")
def original_figures(tmp_path_factory: pytest.TempPathFactory) -> Task3Figures:
    config = ScenarioConfig(max_run_s=5.0)
    return run_on_new_stack(tmp_path_factory.mktemp("original"), "original", config)


def test_tool_velocity_tracks_within_a_tenth_of_a_mm_s_where_the_original_was_off_by_15(
    velkin_figures: Task3Figures,
) -> None:
    """Measured 0.04 / 0.05 mm/s (the README's table): asked within twice that."""
    assert velkin_figures.window_end_s - velkin_figures.window_start_s > 2.0, (
        "a window long enough to judge"
    )
    assert velkin_figures.rms_error_x_mm_s <= 0.1
    assert velkin_figures.rms_error_y_mm_s <= 0.1


def test_the_tool_keeps_within_a_hundredth_of_a_millimetre_of_its_line(
    velkin_figures: Task3Figures,
) -> None:
    """The line through where the tool was at the command, along it, over the window (the
    start's ramp included, the singularity limiter's stop not)."""
    assert velkin_figures.path_deviation_max_mm <= 0.005  # the issue asks for 0.01
    assert velkin_figures.path_deviation_rms_mm <= 0.001
    # its travel each period is the command's: what the path adds up
    assert velkin_figures.travel_rms_error_x_mm_s <= 0.01
    assert velkin_figures.travel_rms_error_y_mm_s <= 0.02


def test_at_rest_before_the_command_there_is_no_chattering(velkin_figures: Task3Figures) -> None:
    assert velkin_figures.rest_max_speed_mm_s <= 0.01


def test_joint3_holds_its_height_within_a_hundredth_of_a_mm(velkin_figures: Task3Figures) -> None:
    assert velkin_figures.joint3_max_deviation_mm <= 0.01


def test_toward_full_stretch_it_stays_stable_within_limits_and_comes_to_rest(
    velkin_figures: Task3Figures,
) -> None:
    assert velkin_figures.max_joint_speed_ratio <= 1.0
    assert velkin_figures.came_to_rest
    assert velkin_figures.final_manipulability >= 0.05 - 1e-3
    assert velkin_figures.reported_singular
    assert "singularity" in velkin_figures.final_limiters


def test_nothing_was_lost_in_lockstep(velkin_figures: Task3Figures) -> None:
    assert velkin_figures.seq_gaps == 0
    assert velkin_figures.states > 4000


def test_the_original_profile_runs_the_same_scenario_and_does_worse(
    velkin_figures: Task3Figures, original_figures: Task3Figures
) -> None:
    original = original_figures
    assert original.profile == "original"
    assert original.rms_error_y_mm_s > 10 * velkin_figures.rms_error_y_mm_s
    assert original.path_deviation_max_mm > 10 * velkin_figures.path_deviation_max_mm
    assert original.joint3_max_deviation_mm > 100, "no gravity term: it sags to its stop"
    # its deadband and PD keep the arm moving at rest: hundreds of mm/s, where velkin is still
    assert original.rest_max_speed_mm_s > 100
    assert not original.came_to_rest


def test_the_readme_headline_table_is_what_this_test_measures(
    velkin_figures: Task3Figures, original_figures: Task3Figures
) -> None:
    """The README's first table (VELKIN_WRITE_README=1 writes it): every figure within 2 % or
    one unit of its last digit of what the two runs above measured."""
    # the profile heads its column; when the run began and how many states it saw depend on the
    # stack's start, not the law
    velkin = [row for row in velkin_figures.rows() if row[0] not in UNTIMED]
    # the original never comes to rest: where its swinging arm is when the run ends is chance
    original = [row for row in original_figures.rows() if row[0] not in (*UNTIMED, *UNSETTLED)]
    table = columns(["velkin", "original"], [velkin, original])
    problems = drift("task3", table)
    assert not problems, "\n".join(problems)
