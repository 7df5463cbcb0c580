"""What a URDF may hold, checked where every process reads one (velkin.robot.model.parse_urdf),
before anything uses a value: its size, its XML's nesting, its names, every number in its links
and joints, masses, inertias, limits and axes. A URDF that breaks a rule is refused with
UrdfError (a ValueError: one line naming the element, exit 2 for a process).

The rules:
- at most MAX_URDF_BYTES (far below the Zenoh message limit: the simulator's NS/sim/robot reply
  carries the URDF, JSON-escaped), MAX_XML_ELEMENTS elements nested at most MAX_XML_DEPTH deep;
- at most MAX_LINKS links, MAX_MOVABLE_JOINTS movable joints (pybullet has 128 degrees of freedom
  a body), link and joint names non-empty, unique and at most MAX_NAME_CHARS long, every joint
  between declared links;
- every number a plain decimal (no nan, inf, hex, `1_0`), finite, at most MAX_MAGNITUDE in size,
  and as many as its attribute takes (xyz: 3, rgba: 4, ...);
- limits: effort and velocity > 0, lower <= upper; damping and friction >= 0; a movable joint's
  axis of non-zero length;
- masses >= 0, and > 0 on a link that a movable joint moves (its child); a massless frame (the
  panda's panda_link8, the iiwa's base: mass 0 on a fixed joint or at the root) is fine, and a
  link without an <inertial> too (pybullet gives it 1 kg);
- inertias: symmetric positive semi-definite whose principal moments meet the triangle
  inequality (I1 + I2 >= I3, to INERTIA_TOLERANCE of the trace: the xarm6's does not quite),
  positive definite on a link that a movable joint moves.
The tree's depth and the chain's length are velkin.robot.chain's (MAX_TREE_DEPTH, MAX_CHAIN_JOINTS).
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path

import numpy as np

#: The largest URDF read (bytes of UTF-8): real arms' are tens of kilobytes; the NS/sim/robot
#: reply, at most twice this once JSON-escaped, stays well below MAX_MESSAGE_BYTES (16 MiB).
MAX_URDF_BYTES = 4 << 20
MAX_XML_DEPTH = 64
MAX_XML_ELEMENTS = 200_000
MAX_LINKS = 4096
MAX_MOVABLE_JOINTS = 120
MAX_NAME_CHARS = 256
#: No URDF number is larger than this (m, rad, kg, N m, ...): no arithmetic on it overflows.
MAX_MAGNITUDE = 1e9
#: The triangle inequality's slack, a fraction of the trace: vendors' URDFs miss it (the xarm6's
#: link3 as pybullet_data ships it by 7.2%, its link2 by 0.4%); a made-up inertia misses by far
#: more (ixx = 5 iyy = 5 izz: by 43%).
INERTIA_TOLERANCE = 0.1
#: A movable joint's axis must be at least this long before it is made a unit vector.
MIN_AXIS_NORM = 1e-9
MOVABLE = ("revolute", "continuous", "prismatic")
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d{1,3})?")
#: attribute -> how many numbers it holds, on the elements of a link or joint that have it.
_COUNTS = {"xyz": 3, "rpy": 3, "size": 3, "scale": 3, "rgba": 4}
_SCALARS = {
    *("value", "ixx", "ixy", "ixz", "iyy", "iyz", "izz", "lower", "upper", "effort", "velocity"),
    *("damping", "friction", "multiplier", "offset", "radius", "length", "rising", "falling"),
    *("soft_lower_limit", "soft_upper_limit", "k_position", "k_velocity"),
}
_INERTIA = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


class UrdfError(ValueError):
    """The URDF breaks one of this module's rules (its text names the element)."""


def shown(text: str, limit: int = 60) -> str:
    """text quoted for a one-line message, cut at `limit` characters."""
    return repr(text if len(text) <= limit else text[:limit] + "...")


def listed(names: Iterable[str], limit: int = 12) -> str:
    """Names for a one-line message: the first `limit` of them, and how many more."""
    items = list(names)
    head = ", ".join(shown(n, 40)[1:-1] for n in items[:limit])
    return head + (f", ... ({len(items) - limit} more)" if len(items) > limit else "")


class _BoundedBuilder(ET.TreeBuilder):
    """A TreeBuilder that stops at MAX_XML_DEPTH levels or MAX_XML_ELEMENTS elements."""

    def __init__(self) -> None:
        super().__init__()
        self.depth = self.count = 0

    def start(self, tag: str, attrs: dict[str, str]) -> ET.Element:
        self.depth += 1
        self.count += 1
        if self.depth > MAX_XML_DEPTH:
            raise UrdfError(f"the URDF's XML is nested deeper than {MAX_XML_DEPTH} levels")
        if self.count > MAX_XML_ELEMENTS:
            raise UrdfError(f"the URDF has more than {MAX_XML_ELEMENTS} XML elements")
        return super().start(tag, attrs)

    def end(self, tag: str) -> ET.Element:
        self.depth -= 1
        return super().end(tag)


def read_xml(text: str) -> ET.Element:
    """The URDF's <robot> element, within the size, depth and element bounds."""
    if len(text) > MAX_URDF_BYTES or len(text.encode("utf-8")) > MAX_URDF_BYTES:
        raise UrdfError(f"the URDF is larger than {MAX_URDF_BYTES >> 20} MiB")
    parser = ET.XMLParser(target=_BoundedBuilder())
    try:
        parser.feed(text)
        root = parser.close()
    except ET.ParseError as error:
        raise UrdfError(f"the URDF is not well-formed XML: {error}") from None
    if root.tag != "robot":
        raise UrdfError(f"the URDF's root element is <{shown(root.tag)[1:-1]}>, not <robot>")
    return root


def _where(owner: ET.Element) -> str:
    return f"{owner.tag} {shown(owner.get('name', ''))}"


def _tag(element: ET.Element, *names: str) -> str:
    shown_attributes = " ".join(f'{n}="{element.get(n, "")[:40]}"' for n in names)
    return f"<{element.tag} {shown_attributes}>"


def numbers(element: ET.Element, attribute: str, owner: ET.Element) -> list[float]:
    """The numbers of one attribute, or UrdfError naming the element."""
    parts = element.get(attribute, "").split()
    wanted = _COUNTS.get(attribute, 1)
    if len(parts) != wanted:
        raise _bad(element, attribute, owner, f"must be {wanted} number{'s' * (wanted > 1)}")
    values = []
    for part in parts:
        if len(part) > 40 or not _NUMBER.fullmatch(part):
            raise _bad(element, attribute, owner, f"{shown(part, 40)} is not a finite decimal")
        value = float(part)
        if not abs(value) <= MAX_MAGNITUDE:
            raise _bad(element, attribute, owner, f"{part} is beyond ±{MAX_MAGNITUDE:g}")
        values.append(value)
    return values


def _bad(element: ET.Element, attribute: str, owner: ET.Element, why: str) -> UrdfError:
    return UrdfError(f"{_where(owner)}: {_tag(element, attribute)}: {why}")


def check_numbers(owner: ET.Element) -> None:
    """Every number in a link's or joint's elements is one (finite, bounded, counted)."""
    for element in owner.iter():
        for attribute in element.attrib:
            if attribute in _COUNTS or (attribute in _SCALARS and element is not owner):
                numbers(element, attribute, owner)


def check_names(links: list[ET.Element], joints: list[ET.Element]) -> None:
    """Non-empty, unique names; bounded counts; every joint between declared links."""
    if len(links) > MAX_LINKS:
        raise UrdfError(f"the URDF has {len(links)} links; velkin takes at most {MAX_LINKS}")
    movable = sum(j.get("type") in MOVABLE for j in joints)
    if movable > MAX_MOVABLE_JOINTS:
        raise UrdfError(
            f"the URDF has {movable} movable joints; velkin takes at most {MAX_MOVABLE_JOINTS}"
        )
    for kind, elements in (("link", links), ("joint", joints)):
        seen: set[str] = set()
        for element in elements:
            name = element.get("name", "")
            if not name:
                raise UrdfError(f"a <{kind}> has no name")
            if len(name) > MAX_NAME_CHARS:
                raise UrdfError(
                    f"<{kind} name={shown(name)}>: longer than {MAX_NAME_CHARS} characters"
                )
            if name in seen:
                raise UrdfError(f"two <{kind}>s are named {shown(name)}")
            seen.add(name)
    declared = {link.get("name", "") for link in links}
    for element in joints:
        for end in ("parent", "child"):
            found = element.find(end)
            name = "" if found is None else found.get("link", "")
            if name and name not in declared:
                raise UrdfError(
                    f"joint {shown(element.get('name', ''))}: its {end} link {shown(name)} is "
                    "not a <link> of the URDF"
                )


def check_joint(element: ET.Element) -> None:
    """A joint's limits, dynamics and axis (its numbers already read as numbers)."""
    where = _where(element)
    limit = element.find("limit")
    if limit is not None:
        for name in ("effort", "velocity"):
            if name in limit.attrib and not numbers(limit, name, element)[0] > 0:
                raise UrdfError(f"{where}: {_tag(limit, name)} must be > 0")
        if {"lower", "upper"} <= set(limit.attrib) and element.get("type") != "continuous":
            (lower,), (upper,) = numbers(limit, "lower", element), numbers(limit, "upper", element)
            if lower > upper:
                raise UrdfError(f"{where}: {_tag(limit, 'lower', 'upper')}: lower must be <= upper")
    dynamics = element.find("dynamics")
    for name in ("damping", "friction"):
        if (
            dynamics is not None
            and name in dynamics.attrib
            and numbers(dynamics, name, element)[0] < 0
        ):
            raise UrdfError(f"{where}: {_tag(dynamics, name)} must be >= 0")
    axis = element.find("axis")
    if element.get("type") not in MOVABLE or axis is None or "xyz" not in axis.attrib:
        return
    if not float(np.linalg.norm(numbers(axis, "xyz", element))) >= MIN_AXIS_NORM:
        raise UrdfError(f"{where}: {_tag(axis, 'xyz')} is a zero axis")


def check_inertial(element: ET.Element, *, moved_by: str | None) -> None:
    """A link's mass and inertia; those of a link a movable joint moves (`moved_by`) > 0."""
    inertial = element.find("inertial")
    if inertial is None:
        return
    where = _where(element)
    mass = inertial.find("mass")
    value = 0.0 if mass is None else numbers(mass, "value", element)[0]
    moves = "" if moved_by is None else f" (joint {shown(moved_by)} moves it)"
    if value < 0 or (moved_by is not None and value <= 0):
        shown_mass = _tag(mass, "value") if mass is not None else "<mass>"
        raise UrdfError(f"{where}: {shown_mass} must be > 0{moves}")
    found = inertial.find("inertia")
    if found is None:
        return
    i = {
        name: numbers(found, name, element)[0] if name in found.attrib else 0.0 for name in _INERTIA
    }
    why = inertia_fault(i, definite=moved_by is not None)
    if why:
        raise UrdfError(f"{where}: {_tag(found, *_INERTIA)} is {why}{moves}")


def inertia_fault(i: dict[str, float], *, definite: bool) -> str | None:
    """Why six inertia entries are not a rigid body's inertia (positive semi-definite, definite
    if asked, principal moments meeting the triangle inequality), or None."""
    tensor = np.array(
        [
            [i["ixx"], i["ixy"], i["ixz"]],
            [i["ixy"], i["iyy"], i["iyz"]],
            [i["ixz"], i["iyz"], i["izz"]],
        ]
    )
    moments = np.linalg.eigvalsh(tensor)
    slack = INERTIA_TOLERANCE * max(float(np.abs(moments).sum()), math.ulp(1.0))
    if definite and not moments[0] > 0:
        return "not positive definite"
    if moments[0] < -slack:
        return "not positive semi-definite"
    if moments[0] + moments[1] < moments[2] - slack:
        return "not a body's inertia (its principal moments break I1 + I2 >= I3)"
    return None


def read_urdf_file(source: Path) -> str:
    """A URDF file's text, exactly as written (no newline translation), at most MAX_URDF_BYTES."""
    with source.open("rb") as file:
        data = file.read(MAX_URDF_BYTES + 1)
    if len(data) > MAX_URDF_BYTES:
        raise UrdfError(f"{source} is larger than {MAX_URDF_BYTES >> 20} MiB: not a URDF")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise UrdfError(
            f"{source} is not UTF-8 text: {error.reason} at byte {error.start}"
        ) from None


def check_robot(root: ET.Element) -> None:
    """Every rule of this module that the <robot> element can break."""
    links, joints = root.findall("link"), root.findall("joint")
    check_names(links, joints)
    for element in [*joints, *links, *root.findall("material")]:
        check_numbers(element)
    for element in joints:
        check_joint(element)
    moved_by = {}
    for element in joints:
        child = element.find("child")
        if element.get("type") in MOVABLE and child is not None:
            moved_by[child.get("link", "")] = element.get("name", "")
    for element in links:
        check_inertial(element, moved_by=moved_by.get(element.get("name", "")))
