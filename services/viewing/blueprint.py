"""The first Rerun layout worth having, for an arm of any number of joints: the arm with its
service calls beside the plots, one small plot per joint (velocity reference against actual,
position, effort: a tab each) over the tool's linear and angular velocity and the limiters.

A joint's plot shows its own series of an entity that holds every joint's (one column each):
the view overrides which series are visible, so the data is logged once, in a few columns. Its
legend would list every joint's series, so it has none: the reference is orange, the actual
blue (velkin.viewing.rerun_log's colours). The time panel starts on simulation time.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun as rr
import rerun.blueprint as rrb

#: Entities of the plots, under /plots. Joint series are named by the joint's name.
JOINT_POSITION = "plots/joint_position"
JOINT_VELOCITY = "plots/joint_velocity"  # /actual and /reference
EFFORT = "plots/effort"
TOOL_VELOCITY = "plots/tool_velocity"  # linear, m/s: /actual and /reference
TOOL_ANGULAR_VELOCITY = "plots/tool_angular_velocity"  # rad/s: /actual and /reference
MANIPULABILITY = "plots/manipulability"
LIMITERS = "plots/limiters"
SCALE = "plots/scale"


def _only(index: int, count: int) -> rr.SeriesLines:
    """Visible: the series `index` of `count`."""
    return rr.SeriesLines.from_fields(visible_series=[i == index for i in range(count)])


def _per_joint(name: str, origin: str, entities: Sequence[str], joints: Sequence[str]) -> rrb.Grid:
    """A grid of plots, one per joint, each showing that joint's series of `entities`."""
    views = [
        rrb.TimeSeriesView(
            name=joint,
            origin=f"/{origin}",
            overrides={f"/{entity}": _only(i, len(joints)) for entity in entities},
            plot_legend=rrb.PlotLegend(visible=False),
        )
        for i, joint in enumerate(joints)
    ]
    return rrb.Grid(*views, name=name, grid_columns=min(len(joints), 4))


def blueprint(robot_entity: str, joints: Sequence[str]) -> rrb.Blueprint:
    """The arm (geometry under robot_entity) and the plots of a chain with these joints."""
    velocity = [f"{JOINT_VELOCITY}/actual", f"{JOINT_VELOCITY}/reference"]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="arm",
                    origin="/",
                    contents=["/**", "- /plots/**", "- /services/**"],
                    overrides={
                        f"{robot_entity}/collision_geometries": rrb.EntityBehavior(visible=False)
                    },
                ),
                rrb.TextLogView(name="service calls", origin="/services"),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.Tabs(
                    _per_joint(
                        "joint velocity: reference (orange) vs actual (blue)",
                        JOINT_VELOCITY,
                        velocity,
                        joints,
                    ),
                    _per_joint("joint position", JOINT_POSITION, [JOINT_POSITION], joints),
                    _per_joint("effort", EFFORT, [EFFORT], joints),
                ),
                rrb.Horizontal(
                    rrb.TimeSeriesView(
                        name="tool velocity (m/s): reference vs actual", origin=f"/{TOOL_VELOCITY}"
                    ),
                    rrb.TimeSeriesView(
                        name="tool angular velocity (rad/s): reference vs actual",
                        origin=f"/{TOOL_ANGULAR_VELOCITY}",
                    ),
                ),
                rrb.Horizontal(
                    rrb.TimeSeriesView(name="manipulability", origin=f"/{MANIPULABILITY}"),
                    rrb.TimeSeriesView(name="tool velocity scale", origin=f"/{SCALE}"),
                    rrb.TimeSeriesView(name="active limiters", origin=f"/{LIMITERS}"),
                ),
                row_shares=[3, 2, 1],
            ),
            column_shares=[2, 3],
        ),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
        collapse_panels=True,
    )
