"""Which of the arm's links are checked against each other: every pair that can meet, as MoveIt's
setup assistant chooses them, less the pairs an SRDF disables.

Left out, as the setup assistant leaves them out:
- links on one body (fixed to each other: Pinocchio's reduced model puts them on one joint);
- adjacent links (one's joint the parent of the other's), which touch at their joint;
- pairs in collision at the home configuration (the "default" pairs), or in at least
  ALWAYS_SHARE of SAMPLES configurations drawn (seeded) within the joint limits (the "always"
  pairs): their geometry overlaps by its modelling, not by a motion;
- an SRDF's `<disable_collisions link1="A" link2="B"/>` (`--srdf FILE`: MoveIt users have one).
Unlike the setup assistant, velkin keeps the pairs that never collided in its samples: a sample
that missed a motion must not make it unchecked, and the broad phase makes far pairs cheap.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio
from numpy.typing import NDArray

from velkin.process import read_bounded
from velkin.robot.urdf_checks import UrdfError, read_xml

#: A pair of link names.
LinkPair = tuple[str, str]
SAMPLES = 200
ALWAYS_SHARE = 0.95
#: The largest SRDF read (bytes).
MAX_SRDF_BYTES = 4 << 20


def self_pairs(
    model: pinocchio.Model,
    geometry: pinocchio.GeometryModel,
    links: int,
    names: Sequence[str],
    *,
    disabled: Sequence[LinkPair],
    home: NDArray[np.float64] | None = None,
) -> list[tuple[int, int]]:
    """The geometry pairs (first < second < links) to check; `names` are each geometry's link,
    `home` Pinocchio's configuration of the home (None: the neutral one)."""
    off = {frozenset(pair) for pair in disabled}
    parents = model.parents
    candidates = []
    for first in range(links):
        for second in range(first + 1, links):
            a = geometry.geometryObjects[first].parentJoint
            b = geometry.geometryObjects[second].parentJoint
            if a == b or parents[a] == b or parents[b] == a:
                continue
            if frozenset((names[first], names[second])) in off:
                continue
            candidates.append((first, second))
    if not candidates:
        return []
    counts, at_home = _collisions(model, geometry, candidates, home)
    return [
        pair
        for pair, count, touching in zip(candidates, counts, at_home, strict=True)
        if not touching and count < ALWAYS_SHARE * SAMPLES
    ]


def _collisions(
    model: pinocchio.Model,
    geometry: pinocchio.GeometryModel,
    candidates: list[tuple[int, int]],
    home: NDArray[np.float64] | None,
) -> tuple[list[int], list[bool]]:
    """How often each candidate pair collides over SAMPLES configurations, and whether at home."""
    probe = pinocchio.GeometryModel(geometry)  # a copy: its own pairs
    probe.removeAllCollisionPairs()
    for first, second in candidates:
        probe.addCollisionPair(pinocchio.CollisionPair(first, second))
    data, probe_data = model.createData(), pinocchio.GeometryData(probe)
    lower = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -math.pi)
    upper = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, math.pi)
    lower, upper = np.maximum(lower, -1e3), np.minimum(upper, 1e3)
    random = np.random.default_rng(0)
    counts = [0] * len(candidates)
    for _ in range(SAMPLES):
        q = pinocchio.normalize(model, random.uniform(lower, upper))
        pinocchio.computeCollisions(model, data, probe, probe_data, q, False)
        for k, result in enumerate(probe_data.collisionResults):
            counts[k] += bool(result.isCollision())
    start = pinocchio.neutral(model) if home is None else home
    pinocchio.computeCollisions(model, data, probe, probe_data, start, False)
    return counts, [bool(r.isCollision()) for r in probe_data.collisionResults]


def srdf_disabled(path: str | Path) -> list[LinkPair]:
    """The link pairs an SRDF file's `<disable_collisions>` elements name (ValueError, one line,
    for a file that cannot be read or is not an SRDF)."""
    source = Path(path).expanduser()
    data = read_bounded(source, MAX_SRDF_BYTES, "SRDF")
    try:
        root = read_xml(data.decode("utf-8"))
    except (UrdfError, UnicodeDecodeError) as error:
        reason = str(error).replace("URDF", "SRDF")
        raise ValueError(f"SRDF {str(source)!r}: {reason}") from None
    pairs = []
    for element in root.iter("disable_collisions"):
        first, second = element.get("link1"), element.get("link2")
        if first and second:
            pairs.append((first, second))
    return pairs
