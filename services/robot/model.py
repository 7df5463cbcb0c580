"""The robot model read from a URDF: its joints (velkin.robot.joint), limits, links and masses,
and the chain between the base link and the tool link (velkin.robot.chain picks it out of the
URDF's tree)."""

from __future__ import annotations

import functools
import hashlib
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from velkin.robot.chain import LockedJoint, extract_chain
from velkin.robot.joint import MOVABLE_TYPES, Joint, JointType, Matrix4
from velkin.robot.urdf_checks import check_robot, read_urdf_file, read_xml

#: Gravity along -z of the URDF's root (m/s^2): the simulator's (velkin.robot.dynamics) and the
#: controller's model's (velkin.robot.rigid_body), kept here so that neither loads the other's
#: engine (the simulator would load Pinocchio for it, 60 ms of each start).
GRAVITY_M_S2 = 9.81


def urdf_path() -> Path:
    """Path of velkin's own URDF (rrbot), the default robot."""
    return Path(str(resources.files("velkin.robot").joinpath("rrbot.urdf")))


@dataclass(frozen=True)
class Link:
    """One URDF link's mass properties."""

    name: str
    mass_kg: float


@dataclass(frozen=True)
class RobotModel:
    """The chain from the base link to the tool link, as the URDF describes it.

    `chain` holds every joint on that path, base to tool: fixed ones (their transform), locked
    ones (their transform at the locked position) and the actuated ones, which `joints` lists.
    """

    name: str
    chain: tuple[Joint, ...]
    links: dict[str, Link]
    urdf_text: str
    base_link: str
    tool_link: str
    locked: tuple[LockedJoint, ...] = ()
    source: Path | None = None  # the URDF file, when read from one (meshes resolve beside it)
    #: folders outside the URDF's own (and its packages') that its meshes may be read from
    mesh_allowed: tuple[Path, ...] = ()

    @functools.cached_property
    def joints(self) -> tuple[Joint, ...]:
        """The actuated joints, base to tool: the configuration's entries, in order."""
        held = {j.name for j in self.locked}
        return tuple(j for j in self.chain if j.actuated and j.name not in held)

    @property
    def joint_names(self) -> list[str]:
        return list(self._joint_names)

    @functools.cached_property
    def _joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @functools.cached_property
    def joint_types(self) -> tuple[JointType, ...]:
        return tuple(j.type for j in self.joints)

    @property
    def locked_positions(self) -> dict[str, float]:
        """Locked joint name -> the position it is held at."""
        return {j.name: j.position for j in self.locked}

    @functools.cached_property
    def urdf_sha256(self) -> str:
        """SHA-256 (hex) of the URDF text as read (of the file's bytes, for a UTF-8 file)."""
        return hashlib.sha256(self.urdf_text.encode("utf-8")).hexdigest()

    @functools.cached_property
    def position_lower(self) -> tuple[float, ...]:
        """Lower position limits, -inf where a joint has none."""
        return tuple(-math.inf if j.lower is None else j.lower for j in self.joints)

    @functools.cached_property
    def position_upper(self) -> tuple[float, ...]:
        """Upper position limits, +inf where a joint has none."""
        return tuple(math.inf if j.upper is None else j.upper for j in self.joints)

    def wrong_length(self, values: Sequence[float], what: str) -> str | None:
        """Why `values` is not one entry per chain joint, or None when it is."""
        if len(values) == len(self.joints):
            return None
        return (
            f"{what} has {len(values)} entries, but {self.name} takes {len(self.joints)}, one "
            f"per joint: {', '.join(self.joint_names)}"
        )

    def unfit_configuration(self, q: Sequence[float], what: str) -> str | None:
        """Why q is not a configuration of the chain (its length, or a joint outside its
        limits), or None when it is one."""
        return self.wrong_length(q, what) or self.outside_limits(q)

    def outside_limits(self, q: Sequence[float]) -> str | None:
        """Why a configuration is outside the joints' position limits, or None when it is not."""
        for joint, value, low, high in zip(
            self.joints, q, self.position_lower, self.position_upper, strict=True
        ):
            if not low <= value <= high:
                return f"{joint.name} = {value} is outside its limits [{low}, {high}]"
        return None

    @functools.cached_property
    def velocity_limits(self) -> tuple[float, ...]:
        """Velocity limits, +inf where a joint has none."""
        return tuple(
            math.inf if j.velocity_limit is None else j.velocity_limit for j in self.joints
        )

    @functools.cached_property
    def effort_limits(self) -> tuple[float, ...]:
        """Effort limits, +inf where a joint has none."""
        return tuple(math.inf if j.effort_limit is None else j.effort_limit for j in self.joints)

    @functools.cached_property
    def damping(self) -> tuple[float, ...]:
        """Viscous joint damping (N m s/rad or N s/m)."""
        return tuple(j.damping for j in self.joints)


def transform_from_origin(xyz: NDArray[np.float64], rpy: NDArray[np.float64]) -> Matrix4:
    """The 4x4 transform of a URDF <origin> (rotation R = Rz(yaw) Ry(pitch) Rx(roll))."""
    roll, pitch, yaw = rpy
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    transform = np.eye(4)
    transform[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    transform[:3, 3] = xyz
    return transform


def _vector(element: ET.Element | None, attribute: str, default: str) -> NDArray[np.float64]:
    text = default if element is None else element.get(attribute, default)
    return np.array([float(v) for v in text.split()])


def _optional_float(element: ET.Element | None, attribute: str) -> float | None:
    if element is None or element.get(attribute) is None:
        return None
    return float(element.get(attribute, "0"))


def _link_of(element: ET.Element, tag: str, joint: str) -> str:
    found = element.find(tag)
    if found is None or not found.get("link"):
        raise ValueError(f"joint {joint!r} has no <{tag} link=...>")
    return found.get("link", "")


def _parse_joint(element: ET.Element) -> Joint:
    name = element.get("name", "")
    joint_type = element.get("type", "")
    if joint_type in ("floating", "planar"):
        raise ValueError(
            f"joint {name!r} is {joint_type}: velkin models fixed-base arms of revolute, "
            "continuous, prismatic and fixed joints"
        )
    if joint_type not in (*MOVABLE_TYPES, "fixed"):
        raise ValueError(f"joint {name!r}: type {joint_type!r} is not supported")
    origin, limit = element.find("origin"), element.find("limit")
    axis = _vector(element.find("axis"), "xyz", "1 0 0")
    if joint_type in MOVABLE_TYPES and not np.linalg.norm(axis) > 0.0:
        raise ValueError(f"joint {name!r} has a zero axis")
    lower, upper = _optional_float(limit, "lower"), _optional_float(limit, "upper")
    if joint_type == "continuous":
        lower = upper = None
    mimic = element.find("mimic")
    return Joint(
        name=name,
        type=joint_type,  # type: ignore[arg-type]
        parent=_link_of(element, "parent", name),
        child=_link_of(element, "child", name),
        parent_from_joint=transform_from_origin(
            _vector(origin, "xyz", "0 0 0"), _vector(origin, "rpy", "0 0 0")
        ),
        axis=axis / (np.linalg.norm(axis) or 1.0),
        lower=lower,
        upper=upper,
        effort_limit=_optional_float(limit, "effort"),
        velocity_limit=_optional_float(limit, "velocity"),
        damping=_optional_float(element.find("dynamics"), "damping") or 0.0,
        mimic=None if mimic is None else mimic.get("joint", ""),
    )


def tree_joints(text: str) -> list[Joint]:
    """Every joint of the URDF text, in the file's order (the chain's and all the others)."""
    return [_parse_joint(e) for e in read_xml(text).findall("joint")]


def parse_urdf(
    text: str, *, base: str | None = None, tool: str | None = None, source: Path | None = None
) -> RobotModel:
    """Parse URDF text into a RobotModel of the chain from `base` to `tool`.

    base defaults to the root link, tool to the end of the chain (velkin.robot.chain.default_tool
    says how it is chosen). Ambiguous or impossible choices raise ValueError naming the options;
    a URDF that breaks velkin.robot.urdf_checks' rules raises UrdfError naming the element.
    """
    root = read_xml(text)
    check_robot(root)
    links = {}
    for element in root.findall("link"):
        mass = element.find("inertial/mass")
        links[element.get("name", "")] = Link(
            name=element.get("name", ""),
            mass_kg=0.0 if mass is None else float(mass.get("value", "0")),
        )
    joints = [_parse_joint(e) for e in root.findall("joint")]
    chain = extract_chain(joints, links=list(links), base=base, tool=tool)
    return RobotModel(
        name=root.get("name", ""),
        chain=chain.joints,
        links=links,
        urdf_text=text,
        base_link=chain.base,
        tool_link=chain.tool,
        locked=chain.locked,
        source=source,
    )


def load_robot(
    path: Path | None = None, *, base: str | None = None, tool: str | None = None
) -> RobotModel:
    """Load (once) the robot model from a URDF file, velkin's own (rrbot) unless a path is given.

    velkin.robot.catalog.load_model also takes a robot's name (rrbot, panda, iiwa, xarm6).
    """
    return _load((path or urdf_path()).resolve(), base, tool)


@functools.cache
def _load(source: Path, base: str | None, tool: str | None) -> RobotModel:
    return parse_urdf(read_urdf_file(source), base=base, tool=tool, source=source)
