"""How a panel of velkin's PNG figures is drawn: a reference over its actual (paired colours, the
reference dashed on top, so that neither hides the other), a least span (a series that holds
still shows as a flat line, not as 1e-17 of noise blown up to fill the panel), the legend beside
the panel (never over the data), and the run's marks: each command the controller took on, each
reset of the simulation, and the windows a scenario's RMS figures were taken over. A stretch
with no sample (a recording that lost messages, a stack that stood) is a gap in the line, never a
straight line across motion that did not happen; command names that would overprint each other
stand in tiers above the panel, and where no tier has room the dotted line alone marks it.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from matplotlib.axes import Axes
from numpy.typing import NDArray

from velkin.schemas.controller import ControllerReference
from velkin.schemas.sim import JointState
from velkin.viewing.colours import actual_rgb, reference_rgb, unit

Array = NDArray[np.float64]
COMMAND_COLOUR, RESET_COLOUR, WINDOW_COLOUR = "0.35", (0.8, 0.1, 0.1), (0.2, 0.7, 0.3)
#: A step between samples over this many times their median step is a gap in the line
GAP_FACTOR = 5.0
LABEL_POINTS, LABEL_TIERS = 7, 3  # command names: their font size, and the tiers they stand in


def gapped(times: Array, values: Array) -> tuple[Array, Array]:
    """The series with a NaN after each step over GAP_FACTOR times the median one, so that
    matplotlib breaks the line there."""
    if len(times) < 3:
        return times, values
    steps = np.diff(times)
    gaps = np.flatnonzero(steps > GAP_FACTOR * max(float(np.median(steps)), 1e-12)) + 1
    if not len(gaps):
        return times, values
    nan_times = (times[gaps - 1] + times[gaps]) / 2
    return np.insert(times, gaps, nan_times), np.insert(values.astype(float), gaps, np.nan)


def label_tiers(
    commands: Sequence[tuple[float, str]], xlim: tuple[float, float], width_points: float
) -> list[int | None]:
    """The tier (0: lowest) each command's name stands in, so that no two overprint; None where
    every tier is taken there. Names are about 0.62 em a character wide."""
    low, high = xlim
    scale = width_points / (high - low if high > low else 1.0)
    ends = [-np.inf] * LABEL_TIERS  # where each tier's last name ends, in points
    tiers: list[int | None] = []
    for at, mode in commands:
        x = (at - low) * scale
        tier = next((k for k, end in enumerate(ends) if x >= end), None)
        if tier is not None:
            ends[tier] = x + 0.62 * LABEL_POINTS * len(mode) + 4
        tiers.append(tier)
    return tiers


@dataclass(frozen=True)
class Marks:
    """Times (simulation seconds) worth a mark on every panel of a run's figures."""

    commands: list[tuple[float, str]] = field(default_factory=list)  # when, the mode taken on
    resets: list[float] = field(default_factory=list)
    windows: list[tuple[float, float]] = field(default_factory=list)  # RMS windows, start..end


def marks_of(
    states: Sequence[JointState],
    references: Sequence[ControllerReference],
    windows: Sequence[tuple[float, float]] = (),
) -> Marks:
    """The commands (a reference whose mode or command differs from the one before: the period
    the controller took a command on) and resets (a state of a new epoch) of a run."""
    commands: list[tuple[float, str]] = [
        (after.sim_time_s, after.mode)
        for before, after in itertools.pairwise(references)
        if (after.mode, after.command) != (before.mode, before.command)
    ]
    resets = [
        after.sim_time_s
        for before, after in itertools.pairwise(states)
        if after.epoch != before.epoch
    ]
    return Marks(commands, resets, list(windows))


def draw_marks(axis: Axes, marks: Marks, *, name_commands: bool = False) -> None:
    """The marks on one panel; `name_commands` writes each command's mode above the panel."""
    for i, (start, end) in enumerate(marks.windows):
        axis.axvspan(
            start, end, color=WINDOW_COLOUR, alpha=0.12, label="RMS window" if i == 0 else None
        )
    for i, (at, _) in enumerate(marks.commands):
        axis.axvline(
            at,
            color=COMMAND_COLOUR,
            linestyle=":",
            linewidth=1,
            label="command" if i == 0 else None,
        )
    if name_commands:
        width = axis.bbox.width * 72 / axis.figure.dpi  # the panel, in points
        tiers = label_tiers(marks.commands, axis.get_xlim(), width)
        for (at, mode), tier in zip(marks.commands, tiers, strict=True):
            if tier is not None:
                axis.annotate(
                    mode, (at, 1.0), xycoords=("data", "axes fraction"),
                    xytext=(2, 2 + tier * (LABEL_POINTS + 2)), textcoords="offset points",
                    fontsize=LABEL_POINTS, color=COMMAND_COLOUR, rotation=0,
                )  # fmt: skip
    for i, at in enumerate(marks.resets):
        axis.axvline(at, color=RESET_COLOUR, linewidth=1.2, label="reset" if i == 0 else None)


def reference_over_actual(
    axis: Axes, reference: tuple[Array, Array], actual: tuple[Array, Array], i: int
) -> None:
    """Series i's reference (times, values), dashed and lighter, over its actual, solid."""
    axis.plot(*gapped(*actual), color=unit(actual_rgb(i)), linewidth=1.0, label="actual", zorder=2)
    axis.plot(
        *gapped(*reference),
        color=unit(reference_rgb(i)),
        linewidth=2.2,
        linestyle=(0, (4, 2)),
        label="reference",
        zorder=3,
    )


def series(axis: Axes, times: Array, values: Array, i: int, label: str | None = None) -> None:
    """Series i alone, in its actual colour."""
    axis.plot(*gapped(times, values), color=unit(actual_rgb(i)), linewidth=1.0, label=label)


def at_least_span(axis: Axes, span: float) -> None:
    """Widen the panel's y range to `span` about its middle, where the data spans less."""
    low, high = axis.get_ylim()
    if high - low < span:
        middle = (low + high) / 2
        axis.set_ylim(middle - span / 2, middle + span / 2)


def legend_beside(axis: Axes) -> None:
    """The panel's legend to its right, outside the data."""
    if axis.get_legend_handles_labels()[0]:
        axis.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0, fontsize=8)
