"""The robot model read from the one URDF: joints, limits, links and masses."""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

JointType = Literal["revolute", "continuous", "prismatic", "fixed"]
Matrix4 = NDArray[np.float64]
#: Where rrbot starts (rad, rad, m): the original's Task 3 start, elbow square, joint 3 at 1 m.
START_POSITION = (0.0, math.pi / 2, 1.0)


def urdf_path() -> Path:
    """Path of the URDF that every part of velkin loads."""
    return Path(str(resources.files("velkin.robot").joinpath("rrbot.urdf")))


@dataclass(frozen=True)
class Joint:
    """One URDF joint: where it sits in its parent, how it moves and how far."""

    name: str
    type: JointType
    parent: str
    child: str
    parent_from_joint: Matrix4
    axis: NDArray[np.float64]
    lower: float | None
    upper: float | None
    effort_limit: float | None
    velocity_limit: float | None
    damping: float

    @property
    def actuated(self) -> bool:
        """True for joints that move (everything but fixed)."""
        return self.type != "fixed"


@dataclass(frozen=True)
class Link:
    """One URDF link's mass properties."""

    name: str
    mass_kg: float


@dataclass(frozen=True)
class RobotModel:
    """The serial chain from the root link to the tool link, as the URDF describes it."""

    name: str
    chain: tuple[Joint, ...]
    links: dict[str, Link]
    urdf_text: str

    @property
    def joints(self) -> tuple[Joint, ...]:
        """The actuated joints, root to tip."""
        return tuple(j for j in self.chain if j.actuated)

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def tool_link(self) -> str:
        return self.chain[-1].child

    @property
    def position_lower(self) -> tuple[float, ...]:
        """Lower position limits, -inf where a joint has none."""
        return tuple(-math.inf if j.lower is None else j.lower for j in self.joints)

    @property
    def position_upper(self) -> tuple[float, ...]:
        """Upper position limits, +inf where a joint has none."""
        return tuple(math.inf if j.upper is None else j.upper for j in self.joints)

    def outside_limits(self, q: Sequence[float]) -> str | None:
        """Why a configuration is outside the joints' position limits, or None when it is not."""
        for joint, value, low, high in zip(
            self.joints, q, self.position_lower, self.position_upper, strict=True
        ):
            if not low <= value <= high:
                return f"{joint.name} = {value} is outside its limits [{low}, {high}]"
        return None

    @property
    def velocity_limits(self) -> tuple[float, ...]:
        """Velocity limits, +inf where a joint has none."""
        return tuple(
            math.inf if j.velocity_limit is None else j.velocity_limit for j in self.joints
        )

    @property
    def effort_limits(self) -> tuple[float, ...]:
        """Effort limits, +inf where a joint has none."""
        return tuple(math.inf if j.effort_limit is None else j.effort_limit for j in self.joints)

    @property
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


def _parse_joint(element: ET.Element) -> Joint:
    name = element.get("name", "")
    joint_type = element.get("type", "")
    if joint_type not in ("revolute", "continuous", "prismatic", "fixed"):
        raise ValueError(f"joint {name!r}: type {joint_type!r} is not supported")
    origin = element.find("origin")
    limit = element.find("limit")
    dynamics = element.find("dynamics")
    axis = _vector(element.find("axis"), "xyz", "1 0 0")
    lower, upper = _optional_float(limit, "lower"), _optional_float(limit, "upper")
    if joint_type == "continuous":
        lower = upper = None
    return Joint(
        name=name,
        type=joint_type,  # type: ignore[arg-type]
        parent=element.find("parent").get("link", ""),  # type: ignore[union-attr]
        child=element.find("child").get("link", ""),  # type: ignore[union-attr]
        parent_from_joint=transform_from_origin(
            _vector(origin, "xyz", "0 0 0"), _vector(origin, "rpy", "0 0 0")
        ),
        axis=axis / np.linalg.norm(axis),
        lower=lower,
        upper=upper,
        effort_limit=_optional_float(limit, "effort"),
        velocity_limit=_optional_float(limit, "velocity"),
        damping=_optional_float(dynamics, "damping") or 0.0,
    )


def _serial_chain(joints: list[Joint]) -> tuple[Joint, ...]:
    """Order the joints root to tip; the URDF must be one unbranched chain."""
    by_parent: dict[str, list[Joint]] = {}
    for joint in joints:
        by_parent.setdefault(joint.parent, []).append(joint)
    children = {j.child for j in joints}
    roots = [p for p in by_parent if p not in children]
    if len(roots) != 1:
        raise ValueError(f"the URDF must have one root link, found {roots}")
    chain: list[Joint] = []
    link = roots[0]
    while link in by_parent:
        if len(by_parent[link]) != 1:
            raise ValueError(f"link {link!r} branches; velkin models one serial chain")
        chain.append(by_parent[link][0])
        link = chain[-1].child
    return tuple(chain)


def parse_urdf(text: str) -> RobotModel:
    """Parse URDF text into a RobotModel."""
    root = ET.fromstring(text)
    links = {}
    for element in root.findall("link"):
        mass = element.find("inertial/mass")
        links[element.get("name", "")] = Link(
            name=element.get("name", ""),
            mass_kg=0.0 if mass is None else float(mass.get("value", "0")),
        )
    chain = _serial_chain([_parse_joint(e) for e in root.findall("joint")])
    return RobotModel(name=root.get("name", ""), chain=chain, links=links, urdf_text=text)


@functools.cache
def load_robot(path: Path | None = None) -> RobotModel:
    """Load (once) the robot model from the URDF, velkin's own unless a path is given."""
    return parse_urdf((path or urdf_path()).read_text(encoding="utf-8"))
