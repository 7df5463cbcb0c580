"""The serial chain of a URDF's tree: the joints on the path from the base link to the tool link.

A URDF is a tree of links joined by joints. velkin controls one path through it:

- base: the root link unless given.
- tool (the controlled frame) unless given, by walking from the base towards the leaves:
  - while exactly one child branch holds movable joints, follow it (fixed side branches such as
    a sensor's link are passed by);
  - once an arm joint is passed, a movable joint whose name or child link's name says it is an
    end effector's (END_EFFECTOR_WORDS: a gripper, a finger, a jaw) is not the arm's: the walk
    stops at the link it moves from, the hand (the Unitree Z1's `gripperStator`, its one-jaw
    `jointGripper` locked, where the rule before took the jaw for a seventh arm joint). Only the
    default is named so: `--tool` chooses any link;
  - where no child branch holds a movable joint, follow the fixed joints to their one leaf (the
    rrbot's `tool`, the iiwa's `lbr_iiwa_link_7`, the xarm6's `link6`); several leaves there
    are ambiguous;
  - where two or more branches with movable joints part, stop at that link if every one of them
    is shorter (in movable joints) than the chain already walked: they are a gripper's fingers,
    and the tool is the hand (the panda's `panda_hand`, its fingers locked). Otherwise (two
    arms on one base, a torso with arms) the tool is ambiguous.
  An ambiguous tool raises ChainError listing the candidate links.
- The chain is every joint on the path from base to tool, in order: fixed joints contribute
  their transform, movable ones (revolute, continuous, prismatic) are the configuration.
- Locked: movable joints off that path (a gripper's fingers, other branches, joints above the
  base) and every mimic joint, held at 0 clamped into their limits.
- Bounds: the tree at most MAX_TREE_DEPTH links deep (the walks below recurse that deep, no
  more), the chain at most MAX_CHAIN_JOINTS movable joints.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

from velkin.robot.joint import Joint, JointType
from velkin.robot.urdf_checks import listed, shown

#: The deepest tree (links from the root to the farthest leaf) and the longest chain (movable
#: joints) velkin takes: real arms have under 30 links on a path and 7 movable joints a chain.
MAX_TREE_DEPTH = 256
MAX_CHAIN_JOINTS = 64


class ChainError(ValueError):
    """The URDF's tree does not give the chain asked for (or no single default one)."""


@dataclass(frozen=True)
class LockedJoint:
    """A movable joint held still: off the base-to-tool path (a gripper, another branch) or a
    mimic joint. It is at `position` (0 clamped into its limits) for the kinematics."""

    name: str
    type: JointType
    position: float
    reason: Literal["off the chain", "mimic"]


@dataclass(frozen=True)
class Chain:
    """The path from base to tool (every joint on it, in order) and the joints locked."""

    base: str
    tool: str
    joints: tuple[Joint, ...]
    locked: tuple[LockedJoint, ...]


class Tree:
    """The URDF's links and joints as a tree: one root, each link with at most one parent."""

    def __init__(self, joints: Sequence[Joint], links: Iterable[str] = ()) -> None:
        self.joints = tuple(joints)
        self.by_child: dict[str, Joint] = {}
        self.by_parent: dict[str, list[Joint]] = {}
        for joint in self.joints:
            if joint.child in self.by_child:
                raise ChainError(f"link {shown(joint.child)} has two parent joints")
            self.by_child[joint.child] = joint
            self.by_parent.setdefault(joint.parent, []).append(joint)
        names = [*links, *(j.parent for j in self.joints), *(j.child for j in self.joints)]
        self.links = tuple(dict.fromkeys(names))
        roots = [link for link in self.links if link not in self.by_child]
        if len(roots) != 1:
            raise ChainError(
                f"the URDF must have one root link, found {len(roots)}: {listed(roots)}"
            )
        self.root = roots[0]
        self._depth: dict[str, int] = {}
        reached, stack = {self.root}, [(self.root, 1)]
        while stack:
            link, depth = stack.pop()
            if depth > MAX_TREE_DEPTH:
                raise ChainError(
                    f"the URDF's tree is more than {MAX_TREE_DEPTH} links deep (at {shown(link)})"
                )
            children = [j.child for j in self.children(link)]
            reached.update(children)
            stack.extend((child, depth + 1) for child in children)
        if cut := [link for link in self.links if link not in reached]:
            raise ChainError(
                f"links {listed(cut)} are not connected to the root {shown(self.root)} (a loop?)"
            )

    def check_link(self, link: str, role: str) -> None:
        if link not in self.links:
            names = listed(self.links)
            raise ChainError(f"{role} link {shown(link)} is not in the URDF; its links: {names}")

    def movable_depth(self, link: str) -> int:
        """The most movable joints on any path from `link` down to a leaf."""
        if link not in self._depth:
            self._depth[link] = max((self.branch_depth(j) for j in self.children(link)), default=0)
        return self._depth[link]

    def branch_depth(self, joint: Joint) -> int:
        """The most movable joints on a path that starts with `joint`."""
        return int(joint.actuated) + self.movable_depth(joint.child)

    def children(self, link: str) -> list[Joint]:
        return self.by_parent.get(link, [])

    def leaves(self, link: str) -> list[str]:
        """The leaf links at or below `link`, in URDF order."""
        below = [leaf for joint in self.children(link) for leaf in self.leaves(joint.child)]
        return below or [link]

    def path(self, base: str, tool: str) -> list[Joint]:
        """The joints from base down to tool, in order."""
        path: list[Joint] = []
        link = tool
        while link != base:
            if link not in self.by_child or len(path) > len(self.joints):
                raise ChainError(
                    f"base link {base!r} is not above tool link {tool!r}: the chain runs from "
                    f"the base down the tree to the tool (the root is {self.root!r})"
                )
            path.append(self.by_child[link])
            link = path[-1].parent
        return path[::-1]


def _ambiguous(tree: Tree, link: str, why: str) -> ChainError:
    candidates = listed(tree.leaves(link))
    return ChainError(
        f"the tool link is ambiguous ({why}): choose one (tool=..., --tool); candidates: "
        f"{candidates}"
    )


#: Words vendors name an end effector's joints or links with (lower case, within the name):
#: such a joint is a gripper's, not the arm's (Franka `panda_finger_joint1`, Unitree
#: `jointGripper`, Kinova `finger_joint`, Robotiq `..._finger_...`)
END_EFFECTOR_WORDS = ("gripper", "finger", "jaw")


def end_effector_joint(joint: Joint) -> bool:
    """Whether a movable joint moves an end effector (its name or child link's says so)."""
    names = f"{joint.name} {joint.child}".lower()
    return joint.actuated and any(word in names for word in END_EFFECTOR_WORDS)


def default_tool(tree: Tree, base: str) -> str:
    """The tool link when none is given (the rule is in this module's docstring)."""
    link, walked = base, 0
    while True:
        branches = [j for j in tree.children(link) if tree.branch_depth(j) > 0]
        if walked > 0 and branches and all(end_effector_joint(j) for j in branches):
            return link  # the hand: what moves from here is a gripper's
        if len(branches) == 1:
            walked += int(branches[0].actuated)
            link = branches[0].child
        elif len(branches) > 1:
            if walked > 0 and all(tree.branch_depth(j) < walked for j in branches):
                return link
            names = listed(j.name for j in branches)
            raise _ambiguous(tree, link, f"branches with movable joints part at {link!r}: {names}")
        else:
            leaves = tree.leaves(link)
            if len(leaves) == 1:
                return leaves[0]
            raise _ambiguous(tree, link, f"link {link!r} ends in {len(leaves)} fixed leaves")


def extract_chain(
    joints: Sequence[Joint],
    *,
    links: Iterable[str] = (),
    base: str | None = None,
    tool: str | None = None,
) -> Chain:
    """The chain from base (default: the root link) to tool (default: default_tool)."""
    tree = Tree(joints, links)
    base = tree.root if base is None else base
    tree.check_link(base, "base")
    if tool is None:
        tool = default_tool(tree, base)
    tree.check_link(tool, "tool")
    path = tree.path(base, tool)
    on_path = {j.name for j in path}
    locked = tuple(
        LockedJoint(
            name=j.name,
            type=j.type,
            position=j.lock_position,
            reason="mimic" if j.mimic is not None else "off the chain",
        )
        for j in tree.joints
        if j.actuated and (j.mimic is not None or j.name not in on_path)
    )
    if not any(j.actuated and j.mimic is None for j in path):
        raise ChainError(f"no movable joint between base {base!r} and tool {tool!r}")
    if (movable := sum(j.actuated for j in path)) > MAX_CHAIN_JOINTS:
        raise ChainError(
            f"the chain from {shown(base)} to {shown(tool)} has {movable} movable joints; velkin "
            f"takes at most {MAX_CHAIN_JOINTS}"
        )
    return Chain(base=base, tool=tool, joints=tuple(path), locked=locked)
