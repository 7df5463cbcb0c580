"""The first Rerun layout worth having, for an arm of any number of joints: the arm with its
service calls beside the plots, one small plot per joint (velocity reference against actual,
position, effort: a tab each) over the tool's linear and angular velocity and the limiters.

A joint's plot shows its own series of an entity that holds every joint's (one column each):
the view overrides which series are visible, so the data is logged once, in a few columns. Its
legend would list every joint's series, so it has none: each joint has its hue, the actual in
the full colour and the reference lighter and wider (velkin.viewing.colours, as in the PNGs). The
time panel starts on simulation time. The 3D view looks at the arm's whole workspace (the
camera is placed from velkin.viewing.arm.ArmView.workspace) over a dark background, on which
pale URDF geometry and the tool path stand out in the native and the web viewer alike.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

#: Entities of the plots, under /plots. Joint series are named by the joint's name.
JOINT_POSITION = "plots/joint_position"
JOINT_VELOCITY = "plots/joint_velocity"  # /actual and /reference
EFFORT = "plots/effort"
#: the tool's: /actual (from the joint states), /reference (the controller's), /commanded
#: (the tool command in force, from NS/controller/tool)
TOOL_VELOCITY = "plots/tool_velocity"  # linear, m/s
TOOL_ANGULAR_VELOCITY = "plots/tool_angular_velocity"  # rad/s
MANIPULABILITY = "plots/manipulability"
LIMITERS = "plots/limiters"
SCALE = "plots/scale"
BACKGROUND = (38, 42, 48)  # of the 3D view: dark, for pale geometry
GRID = (110, 118, 128)
CAMERA_DISTANCE = 2.4  # workspace radii from its centre: the whole sphere in a 60 degree view
CAMERA_DIRECTION = (1.0, -1.2, 0.7)  # from the centre, in the base frame (z up)


def camera(centre: Sequence[float] | np.ndarray, radius_m: float) -> rrb.EyeControls3D:
    """An orbiting eye on the centre of a workspace sphere, far enough to see it whole."""
    direction = np.array(CAMERA_DIRECTION) / np.linalg.norm(CAMERA_DIRECTION)
    target = np.array(centre, dtype=float)
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=(target + CAMERA_DISTANCE * radius_m * direction).tolist(),
        look_target=target.tolist(),
        eye_up=[0.0, 0.0, 1.0],
    )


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


def _arm(robot_entity: str, eye: rrb.EyeControls3D | None) -> rrb.Spatial3DView:
    """The arm's visual geometry (not its collision shapes), the tool and its path."""
    return rrb.Spatial3DView(
        name="arm",
        origin="/",
        contents=["/**", "- /plots/**", "- /services/**"],
        overrides={f"{robot_entity}/collision_geometries": rrb.EntityBehavior(visible=False)},
        background=rrb.Background(kind=rrb.BackgroundKind.SolidColor, color=BACKGROUND),
        line_grid=rrb.LineGrid3D(visible=True, color=GRID),
        eye_controls=eye,
    )


def blueprint(
    robot_entity: str, joints: Sequence[str], eye: rrb.EyeControls3D | None = None
) -> rrb.Blueprint:
    """The arm (geometry under robot_entity, seen from `eye`) and the plots of a chain with these
    joints."""
    velocity = [f"{JOINT_VELOCITY}/actual", f"{JOINT_VELOCITY}/reference"]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                _arm(robot_entity, eye),
                rrb.TextLogView(name="service calls", origin="/services"),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.Tabs(
                    _per_joint(
                        "joint velocity: reference (light) vs actual",
                        JOINT_VELOCITY,
                        velocity,
                        joints,
                    ),
                    _per_joint("joint position", JOINT_POSITION, [JOINT_POSITION], joints),
                    _per_joint("effort", EFFORT, [EFFORT], joints),
                ),
                rrb.Horizontal(
                    rrb.TimeSeriesView(
                        name="tool velocity (m/s): command, reference, actual",
                        origin=f"/{TOOL_VELOCITY}",
                    ),
                    rrb.TimeSeriesView(
                        name="tool angular velocity (rad/s): command, reference, actual",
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
