"""`velkin foxglove-layout`: a Foxglove layout for a velkin run (a recording or a live stack).

The 3D panel draws the arm from `/robot_description` (Foxglove's URDF layer, reading the topic)
moved by `/tf`, with the commanded tool velocity as an arrow (`/commanded_twist`); beside it
the tool's measured velocity against the commanded one, the joint velocities against their
reference, and the controller's latest reference as raw fields. Built with the foxglove-sdk's
layout classes; `schemas/foxglove/velkin-layout.json` is this for the namespace rrbot (a test
keeps the two equal). Import it in Foxglove with Layouts > Import from file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from foxglove import layouts

from velkin.recording.foxglove import COMMANDED_TWIST_TOPIC, ROBOT_DESCRIPTION_TOPIC
from velkin.schemas.base import DEFAULT_NAMESPACE
from velkin.viewing.colours import actual_rgb, reference_rgb

AXES = ("x", "y", "z")


def _hex(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


JOINTS_PLOTTED = 7  # joint entries drawn by default; a shorter arm leaves the others empty


def _paired(
    title: str, unit: str, labels: list[str], actual: str, reference: str, *, called: str
) -> layouts.PlotPanel:
    """A plot of actual against reference per label: `actual` and `reference` are message
    paths with `{i}` for the entry; the reference (`called` so) lighter and dashed, as in
    velkin's PNGs."""
    series = []
    for i, label in enumerate(labels):
        series += [
            layouts.PlotSeries(value=actual.format(i=i), label=label, color=_hex(actual_rgb(i))),
            layouts.PlotSeries(
                value=reference.format(i=i),
                label=f"{label} {called}",
                color=_hex(reference_rgb(i)),
                line_style="dashed",
            ),
        ]
    config = layouts.PlotConfig(paths=series, y_axis_label=unit, show_legend=True)
    return layouts.PlotPanel(title=f"{title} ({unit})", config=config)


def _tool_velocity(ns: str) -> layouts.PlotPanel:
    return _paired(
        "tool velocity",
        "m/s",
        [f"v{axis}" for axis in AXES],
        f"/{ns}/controller/tool.twist[{{i}}]",
        f"/{ns}/controller/tool.commanded_twist[{{i}}]",
        called="commanded",
    )


def _joint_velocities(ns: str, joints: int) -> layouts.PlotPanel:
    return _paired(
        "joint velocities",
        "rad/s or m/s",
        [f"joint {i + 1}" for i in range(joints)],
        f"/{ns}/sim/joint_states.velocity[{{i}}]",
        f"/{ns}/controller/reference.joint_velocity[{{i}}]",
        called="reference",
    )


def _arm() -> layouts.ThreeDeePanel:
    urdf = layouts.BaseRendererUrdfLayerSettings(
        layer_id="foxglove.Urdf",
        label="arm",
        source_type="topic",
        topic=ROBOT_DESCRIPTION_TOPIC,
        control_mode="transforms",
        display_mode="visual",
    )
    config = layouts.ThreeDeeConfig(
        layers={"velkin-arm": urdf},
        topics={COMMANDED_TWIST_TOPIC: layouts.BaseRendererSceneUpdateTopicSettings(visible=True)},
    )
    return layouts.ThreeDeePanel(title="arm", config=config)


def layout(namespace: str = DEFAULT_NAMESPACE, joints: int = JOINTS_PLOTTED) -> str:
    """The layout's JSON, for the stack or recording under `namespace`."""
    plots = layouts.SplitContainer(
        direction="column",
        items=[
            layouts.SplitItem(content=_tool_velocity(namespace)),
            layouts.SplitItem(content=_joint_velocities(namespace, joints)),
            layouts.SplitItem(
                proportion=0.6,
                content=layouts.RawMessagesPanel(
                    title="controller reference",
                    config=layouts.RawMessagesConfig(
                        topic_path=f"/{namespace}/controller/reference"
                    ),
                ),
            ),
        ],
    )
    content = layouts.SplitContainer(
        direction="row",
        items=[
            layouts.SplitItem(proportion=1.2, content=_arm()),
            layouts.SplitItem(content=plots),
        ],
    )
    text = layouts.Layout(content=content).to_json()
    return json.dumps(json.loads(text), indent=2, sort_keys=True) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--joints",
        type=int,
        default=JOINTS_PLOTTED,
        help="how many joints the joint-velocity plot draws (default: %(default)s; an arm with "
        "fewer leaves the rest empty)",
    )
    parser.add_argument(
        "--namespace",
        default=DEFAULT_NAMESPACE,
        help="the namespace the run was under (default: %(default)s)",
    )
    parser.add_argument(
        "--output", type=Path, help="write the layout here (default: standard output)"
    )


def main(args: argparse.Namespace) -> int:
    if args.joints < 1:
        raise ValueError("--joints must be at least 1")
    text = layout(args.namespace, args.joints)
    if args.output is None:
        sys.stdout.write(text)
    else:
        args.output.write_text(text, encoding="utf-8")
        print(f"wrote {args.output}: in Foxglove, Layouts > Import from file", file=sys.stderr)
    return 0
