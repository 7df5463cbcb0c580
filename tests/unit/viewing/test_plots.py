"""The PNG figures of a run, drawn from a real lockstep run of rrbot (the simulator and the
controller core in this process): paired colours, a reference that shows where it coincides,
least spans, legends beside the data, one unit per error panel with the error's sign, the marks
of commands, resets and RMS windows, and the manipulability and limiter figures."""

from __future__ import annotations

import colorsys
import itertools
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import matplotlib.image
import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from velkin.recording.mcap_io import Run
from velkin.robot.model import load_robot
from velkin.scenarios.local_loop import control_loop
from velkin.schemas.sim import ResetRequest
from velkin.viewing.plot import ERROR_SPAN, VELOCITY_SPAN, figures, plot_run

WINDOW_S = (1.0, 1.8)
TOOL_COMMAND = (0.0, 0.2, 0.0)
JOINT_COMMAND = (0.1, -0.1, 0.0)  # joint 3 holds still: its panel must not blow up noise


@pytest.fixture(scope="module")
def run() -> Run:
    """Rest, a tool command, a joint command, a reset, stop."""
    with control_loop() as loop:
        loop.run(0.5)
        loop.core.set_command("end_effector_velocity", TOOL_COMMAND, None)
        loop.run(1.5)
        loop.core.set_command("joint_velocity", JOINT_COMMAND, None)
        loop.run(0.5)
        loop.simulator.reset(ResetRequest())
        loop.run(0.3)
        loop.core.set_command("stop", (0.0, 0.0, 0.0), None)
        loop.run(0.4)
        return Run(namespace="plots", states=loop.states, references=loop.references)


@pytest.fixture(scope="module")
def drawn(run: Run) -> Iterator[dict[str, Figure]]:
    import matplotlib.pyplot as plt

    drawn = figures(run, load_robot(), windows=[WINDOW_S])
    for figure in drawn.values():
        figure.canvas.draw()  # lay out: the legends' and axes' places are final
    yield drawn
    for figure in drawn.values():
        plt.close(figure)


def _panels(figure: Figure) -> list[Axes]:
    return [axis for axis in figure.axes if axis.get_ylabel()]


def _line(axis: Axes, label: str) -> Line2D:
    return next(line for line in axis.get_lines() if line.get_label() == label)


def _hls(line: Line2D) -> tuple[float, float, float]:
    import matplotlib.colors

    r, g, b = matplotlib.colors.to_rgb(line.get_color())
    return colorsys.rgb_to_hls(r, g, b)


@pytest.mark.parametrize("name", ["joint_velocities.png", "tool_velocity.png"])
def test_reference_and_actual_share_a_hue_and_the_reference_shows_on_top(
    drawn: dict[str, Figure], name: str
) -> None:
    hues = []
    for axis in _panels(drawn[name]):
        reference, actual = _line(axis, "reference"), _line(axis, "actual")
        (hue, light, _), (reference_hue, reference_light, _) = _hls(actual), _hls(reference)
        assert reference_hue == pytest.approx(hue, abs=0.02)
        assert reference_light > light
        assert reference.get_linestyle() == "--"
        assert reference.get_zorder() > actual.get_zorder()
        hues.append(hue)
    assert len({round(h, 2) for h in hues}) == len(hues), "each panel its own hue"


def test_a_still_series_shows_flat_not_its_noise_blown_up(drawn: dict[str, Figure]) -> None:
    joint3 = _panels(drawn["joint_velocities.png"])[2]
    low, high = joint3.get_ylim()
    assert high - low >= VELOCITY_SPAN
    vz = _panels(drawn["tool_velocity.png"])[2]
    assert np.ptp(_line(vz, "actual").get_ydata()) < 1e-9  # the planar arm never moves in z
    assert np.subtract(*vz.get_ylim()[::-1]) >= VELOCITY_SPAN
    for axis in _panels(drawn["tracking_error.png"]):
        assert np.subtract(*axis.get_ylim()[::-1]) >= ERROR_SPAN


@pytest.mark.parametrize(
    "name",
    [
        "joint_velocities.png",
        "tool_velocity.png",
        "tracking_error.png",
        "efforts.png",
        "manipulability.png",
        "limiters.png",
    ],
)
def test_legends_stand_beside_the_data(drawn: dict[str, Figure], name: str) -> None:
    figure = drawn[name]
    renderer = figure.canvas.get_renderer()  # type: ignore[attr-defined]
    for axis in _panels(figure):
        legend = axis.get_legend()
        if legend is None:
            continue
        box, data = legend.get_window_extent(renderer), axis.get_window_extent(renderer)
        assert box.x0 >= data.x1, f"{name}: {axis.get_ylabel()}'s legend covers its data"
        assert box.x1 <= figure.bbox.x1 + 1, f"{name}: the legend is cut off"


def test_each_error_panel_has_one_unit_and_the_error_is_actual_minus_reference(
    drawn: dict[str, Figure], run: Run
) -> None:
    figure = drawn["tracking_error.png"]
    assert "actual - reference" in figure.get_suptitle()
    labels = [axis.get_ylabel() for axis in _panels(figure)]
    assert labels == ["tool (mm/s)", "joints (mrad/s)", "joints (mm/s)"]
    joints = _panels(figure)[1]
    error = np.asarray(_line(joints, "joint1").get_ydata(), dtype=float)
    t = np.array([s.sim_time_s for s in run.states])
    reference = np.interp(
        t,
        [r.sim_time_s for r in run.references],
        [r.joint_velocity[0] for r in run.references],
    )
    actual = np.array([s.velocity[0] for s in run.states])
    np.testing.assert_allclose(error, 1e3 * (actual - reference))
    assert np.max(np.abs(error)) > 0.1  # the ramps leave an error worth its sign


def _vertical_lines(axis: Axes, colour: Any) -> list[float]:
    import matplotlib.colors

    return sorted(
        float(np.asarray(line.get_xdata())[0])
        for line in axis.get_lines()
        if len(set(np.asarray(line.get_xdata()).tolist())) == 1
        and matplotlib.colors.same_color(line.get_color(), colour)
    )


def test_every_figure_marks_the_commands_the_reset_and_the_rms_window(
    drawn: dict[str, Figure], run: Run
) -> None:
    from velkin.viewing.plot_style import COMMAND_COLOUR, RESET_COLOUR

    modes = [(r.sim_time_s, r.mode, r.command) for r in run.references]
    taken = [b[0] for a, b in itertools.pairwise(modes) if a[1:] != b[1:]]
    assert len(taken) == 3  # the tool command, the joint command, stop
    reset = next(
        b.sim_time_s for a, b in zip(run.states, run.states[1:], strict=False) if b.epoch != a.epoch
    )
    for name, figure in drawn.items():
        for axis in _panels(figure):
            assert _vertical_lines(axis, COMMAND_COLOUR) == pytest.approx(taken), name
            assert _vertical_lines(axis, RESET_COLOUR) == pytest.approx([reset]), name
            spans = [p.get_x() for p in axis.patches if p.get_label() == "RMS window"]  # type: ignore[attr-defined]
            assert spans == pytest.approx([WINDOW_S[0]]), name
    first = _panels(drawn["joint_velocities.png"])[0]
    assert [t.get_text() for t in first.texts] == [
        "end_effector_velocity",
        "joint_velocity",
        "stop",
    ]


def test_manipulability_and_limiters_have_figures_of_their_own(
    drawn: dict[str, Figure], run: Run
) -> None:
    (manipulability,) = _panels(drawn["manipulability.png"])
    plotted = np.asarray(manipulability.get_lines()[0].get_ydata(), dtype=float)
    np.testing.assert_allclose(plotted, [r.manipulability for r in run.references])
    active, _ = _panels(drawn["limiters.png"])
    kinds = [tick.get_text() for tick in active.get_yticklabels()]
    assert "acceleration_limit" in kinds
    assert "singularity" in kinds
    ramps = sum(1 for r in run.references if any("acceleration" in n for n in r.limiters))
    assert ramps > 0
    assert len(active.collections) == len(kinds)


def test_plot_run_writes_every_figure(run: Run, tmp_path: Path) -> None:
    paths = plot_run(run, tmp_path, model=load_robot(), windows=[WINDOW_S])
    assert {p.name for p in paths} == set(figures(run, load_robot()).keys())
    for path in paths:
        assert matplotlib.image.imread(path).shape[1] > 1000


def test_a_stretch_with_no_samples_is_a_gap_in_the_line_not_a_straight_one(run: Run) -> None:
    """Half a second of joint states lost from the tool command's stretch: the actual lines
    break there, and everywhere else they are the samples as recorded."""
    import matplotlib.pyplot as plt

    kept = [s for s in run.states if not 1.0 <= s.sim_time_s < 1.5]
    lost = Run(namespace=run.namespace, states=kept, references=run.references)
    figure = figures(lost, load_robot())["joint_velocities.png"]
    try:
        for i, axis in enumerate(_panels(figure)):
            times = np.asarray(_line(axis, "actual").get_xdata(), dtype=float)
            values = np.asarray(_line(axis, "actual").get_ydata(), dtype=float)
            gaps = np.flatnonzero(np.isnan(values))
            assert len(gaps) == 1, "one break, at the lost stretch"
            assert 1.0 <= times[gaps[0]] < 1.5
            recorded = [s.velocity[i] for s in kept]
            np.testing.assert_array_equal(np.delete(values, gaps), recorded)
    finally:
        plt.close(figure)


def test_command_names_close_together_never_overprint() -> None:
    """Ten commands 20 ms apart on a 3 s panel: the names that stand do not overlap, in up to
    LABEL_TIERS tiers; the rest are marked by their dotted line alone."""
    import matplotlib.pyplot as plt

    from velkin.viewing.plot_style import LABEL_TIERS, Marks, draw_marks

    commands = [(1.0 + 0.02 * k, "end_effector_velocity") for k in range(10)]
    commands.append((2.5, "stop"))
    figure, axis = plt.subplots(figsize=(11, 2.6))
    try:
        axis.plot([0.0, 3.0], [0.0, 1.0])
        draw_marks(axis, Marks(commands=commands), name_commands=True)
        figure.canvas.draw()
        boxes = [text.get_window_extent() for text in axis.texts]
        names = [text.get_text() for text in axis.texts]
        assert names == ["end_effector_velocity"] * LABEL_TIERS + ["stop"]
        for a, b in itertools.combinations(boxes, 2):
            assert not a.overlaps(b), "two names overprint"
    finally:
        plt.close(figure)
