"""The arm in Rerun: its URDF's geometry (meshes and all), its chain moved by the joint states, and
the tool frame's axes.

Rerun's URDF loader logs every link's visual and collision geometry under `/<robot name>/` in
the link's coordinate frame, and the joints' rest transforms in `/tf_static`. Each joint of the
chain then gets a transform per joint state in `/transforms/<joint>` (the loader's own joint
transform at the state's position); the joints held off the chain (fingers, mimic joints) get
theirs once, with the first states, at the position velkin locks them at (temporal: Rerun
refuses a second static transform of a frame that /tf_static already has). The tool frame's axes
are drawn in that frame, so that they follow the arm without a transform of their own.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from velkin.robot.catalog import loadable_urdf
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.model import RobotModel

Array = NDArray[np.float64]
TOOL_ENTITY = "world/tool"
TOOL_AXIS_LENGTH_M = 0.2
WORKSPACE_SAMPLES = 512  # configurations sampled for the camera's view of the workspace
UNLIMITED_RAD = np.pi  # the range sampled of a joint without limits


def urdf_tree(model: RobotModel, package_path: str | None = None) -> rr.urdf.UrdfTree:
    """Rerun's tree of the model's URDF, its meshes at their absolute paths (MeshNotFound names a
    missing one)."""
    with tempfile.TemporaryDirectory(prefix="velkin-view-") as folder:
        path = Path(folder) / f"{model.name or 'robot'}.urdf"
        path.write_text(loadable_urdf(model, package_path), encoding="utf-8")
        return rr.urdf.UrdfTree.from_file_path(str(path))  # parsed here: the file may go


class ArmView:
    """One arm's geometry, joint transforms and kinematics, for one RecordingStream."""

    def __init__(self, model: RobotModel, *, package_path: str | None = None) -> None:
        self.model = model
        self.kinematics = ChainKinematics(model)
        self.tree = urdf_tree(model, package_path)
        joints = {j.name: j for j in self.tree.joints()}
        self.moving = [joints[name] for name in model.joint_names]
        self.held = [(joints[j.name], j.position) for j in model.locked if j.name in joints]
        self._held_logged = False

    @property
    def robot_entity(self) -> str:
        """Where the loader logs the geometry: `/<robot name>`."""
        return f"/{self.tree.name}"

    def log_static(self, recording: rr.RecordingStream) -> None:
        """The geometry and the tool frame's axes."""
        self.tree.log_urdf_to_recording(recording)
        recording.log(
            TOOL_ENTITY,
            rr.CoordinateFrame(self.model.tool_link),
            rr.TransformAxes3D(TOOL_AXIS_LENGTH_M, show_frame=True),
            static=True,
        )

    def log_joints(
        self, recording: rr.RecordingStream, times: Sequence[rr.TimeColumn], q: Array
    ) -> None:
        """Each chain joint's transform at each row of q (M, N), in columns; the first time, the
        held joints' too."""
        columns = [(joint, q[:, i].tolist()) for i, joint in enumerate(self.moving)]
        if not self._held_logged:
            columns += [(joint, [position] * len(q)) for joint, position in self.held]
            self._held_logged = True
        for joint, values in columns:
            recording.send_columns(
                f"transforms/{joint.name}",
                indexes=times,
                columns=joint.compute_transform_columns(values, clamp=False),
            )

    def tool_positions(self, q: Array) -> Array:
        """The tool frame's origin (M, 3) in the base link's frame."""
        positions: Array = self.kinematics.frames(q).world_from_tool[:, :3, 3]
        return positions

    def tool_twists(self, q: Array, qdot: Array) -> Array:
        """The tool's twist (M, 6), vx, vy, vz, wx, wy, wz, in the base link's axes: J(q) qdot."""
        twists: Array = np.einsum("mij,mj->mi", self.kinematics.jacobian(q), qdot)
        return twists

    def workspace(self) -> tuple[Array, float]:
        """The centre and radius (m) of a sphere holding the base and every joint and tool
        position of configurations sampled within the joint limits (a fixed seed: the same view
        each run). The camera is set to see it whole."""
        lower = np.maximum(np.array(self.model.position_lower), -UNLIMITED_RAD)
        upper = np.minimum(np.array(self.model.position_upper), UNLIMITED_RAD)
        q = np.random.default_rng(0).uniform(lower, upper, (WORKSPACE_SAMPLES, len(lower)))
        frames = self.kinematics.frames(q)
        points = np.concatenate(
            [np.zeros((1, 3)), frames.origins.reshape(-1, 3), frames.world_from_tool[:, :3, 3]]
        )
        low, high = points.min(axis=0), points.max(axis=0)
        centre = (low + high) / 2
        return centre, float(np.max(np.linalg.norm(points - centre, axis=1)))
