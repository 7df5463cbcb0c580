"""The distances the controller keeps (velkin.robot.collision: coal through Pinocchio) against
pybullet's closest points, an implementation that shares none of its code, on real arms and their
meshes; each pair's row against the distance's own change; the pairs left out.

Measured here (30 configurations drawn within the limits, a box, a ball and a tilted post): coal's
distance is pybullet's plus pybullet's 1 mm margin (it reports a convex shape's distance less it)
to 0.02-0.08 mm median, never more than 0.003 mm farther, and at most 0.74 mm nearer on the Panda
and the iiwa. On the xArm 6 one pair of 434 read 22 mm nearer than pybullet's: nearer is the safe
side (each mesh is its convex hull, which holds the mesh).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import msgspec
import numpy as np
import pybullet
import pytest

from velkin.controller.keep_clear import add_collision_arguments, collision_settings
from velkin.robot.catalog import home_position, load_model
from velkin.robot.clearance import keeps_every_damper
from velkin.robot.collision import REMEASURE_PERIODS, CollisionModel
from velkin.robot.collision_pairs import srdf_disabled
from velkin.robot.dynamics import PybulletClient
from velkin.robot.rigid_body import RigidBody
from velkin.schemas.scene import Scene
from velkin.sim.scene import SceneBodies

#: pybullet reports a convex shape's distance less its collision margin (1 mm)
PYBULLET_MARGIN_M = 0.001
OBSTACLES = {
    "obstacles": [
        {"name": "box", "box": [0.3, 0.2, 0.1], "position": [0.45, 0.1, 0.3],
         "quaternion": [0.0937, 0.1873, 0.281, 0.9366]},
        {"name": "ball", "sphere": 0.07, "position": [0.3, -0.3, 0.5]},
        {"name": "post", "cylinder": [0.05, 0.6], "position": [-0.35, 0.3, 0.3],
         "quaternion": [0.2873, 0.0, 0.0, 0.9578]},
    ]
}  # fmt: skip


def scene() -> Scene:
    return msgspec.convert(OBSTACLES, type=Scene)


def distances(model: CollisionModel, q: np.ndarray) -> dict[str, float]:
    """The nearest distance of each link-obstacle pair within the influence distance."""
    model._checked_at = None  # a broad phase at every call: q jumps
    clearance = model.clearance(q)
    found: dict[str, float] = {}
    for name, distance in zip(clearance.names, clearance.distances.tolist(), strict=True):
        pair = name.split(":", 1)[1]
        found[pair] = min(found.get(pair, np.inf), distance)
    return found


def pybullet_distance(client: PybulletClient, bodies: SceneBodies, pair: str) -> float | None:
    link, obstacle = pair.split(":")
    links = {
        pybullet.getJointInfo(client.body, j, physicsClientId=client.client)[12].decode(): j
        for j in range(pybullet.getNumJoints(client.body, physicsClientId=client.client))
    }
    body = next(b for b, name in bodies.bodies.items() if name == obstacle)
    points = pybullet.getClosestPoints(
        client.body, body, 1.0, linkIndexA=links.get(link, -1), physicsClientId=client.client
    )
    return min(p[8] for p in points) if points else None


@pytest.mark.parametrize("robot", ["panda", "xarm6", "iiwa"])
def test_distances_agree_with_pybullet(robot: str) -> None:
    model = load_model(robot)
    collisions = CollisionModel(RigidBody(model), scene().obstacles, self_collision=False,
                                influence_m=0.5)  # fmt: skip
    client = PybulletClient(model)
    assert client.client is not None
    bodies = SceneBodies(client.client, client.body, model.base_link, scene().obstacles)
    random = np.random.default_rng(3)
    gaps = []
    for _ in range(30):
        q = random.uniform(model.position_lower, model.position_upper)
        for value, joint in zip(q, client.joint_indices, strict=True):
            pybullet.resetJointState(client.body, joint, value, physicsClientId=client.client)
        for pair, ours in distances(collisions, q).items():
            theirs = pybullet_distance(client, bodies, pair)
            if theirs is not None and ours > 0.005:  # apart: both measure a distance
                gaps.append(ours - theirs - PYBULLET_MARGIN_M)
    client.close()
    assert len(gaps) > 300
    assert abs(float(np.median(gaps))) < 1e-4
    assert max(gaps) < 3e-4  # never farther than pybullet says
    if robot != "xarm6":
        assert min(gaps) > -1e-3


@pytest.mark.parametrize("robot", ["panda", "xarm6", "rrbot"])
def test_each_row_is_its_distances_rate(robot: str) -> None:
    """d(q + h v) - d(q) = h row . v: the witness points' Jacobians along the normal (h = 1e-5:
    smaller steps meet GJK's tolerance)."""
    model = load_model(robot)
    body = RigidBody(model)
    q = np.array(home_position(model))
    tool = body.tool_pose(q)[:3, 3]
    obstacles = msgspec.convert({"obstacles": [
        {"name": "ball", "sphere": 0.05, "position": [float(tool[0]) + 0.1, float(tool[1]),
                                                     float(tool[2])]},
    ]}, type=Scene).obstacles  # fmt: skip
    collisions = CollisionModel(body, obstacles)
    random, step, checked = np.random.default_rng(0), 1e-5, 0
    clearance = collisions.clearance(q)
    before = distances(collisions, q)
    for _ in range(5):
        v = random.normal(size=len(q))
        ahead, behind = distances(collisions, q + step * v), distances(collisions, q - step * v)
        for row, name in zip(clearance.matrix, clearance.names, strict=True):
            pair = name.split(":", 1)[1]
            forward = (ahead[pair] - before[pair]) / step
            backward = (before[pair] - behind[pair]) / step
            if abs(forward - backward) > 1e-3:  # a kink: two faces parallel, the nearest switches
                continue
            assert forward == pytest.approx(float(row @ v), abs=1e-3), pair
            checked += 1
    assert checked >= 5


@pytest.mark.parametrize("robot", ["panda", "xarm6"])
def test_a_period_left_unmeasured_keeps_every_damper(robot: str) -> None:
    """Over a seeded random walk among the obstacles and the arm's own pairs (2,000 periods of
    1 ms, spells of slow and of fast joints, up to their limits), every period the bounds leave
    unmeasured is one whose velocity keeps every damper as an exact measurement finds them; most
    of the slow periods are left unmeasured; and the nearest pair reported is measured again at
    least every REMEASURE_PERIODS periods, each time the exact measurement's pair."""
    model = load_model(robot)
    body = RigidBody(model)
    bounded, exact = (CollisionModel(body, scene().obstacles) for _ in range(2))
    random = np.random.default_rng(11)
    q, limits = np.array(home_position(model)), np.array(model.velocity_limits)
    lower, upper = np.array(model.position_lower), np.array(model.position_upper)
    qdot, spell, in_a_row, last_nearest = np.zeros(q.size), 0.05, 0, None
    left, near_left, slow, refreshed = 0, 0, [], 0
    for period in range(2000):
        if period % 250 == 0:
            spell = [0.05, 0.3, 1.0][period // 250 % 3]  # of the joints' limits
        qdot = 0.95 * qdot + 0.05 * random.uniform(-1.0, 1.0, q.size) * limits * spell * 4
        qdot = np.clip(qdot, -limits, limits)
        cleared = bounded.clearance(q, qdot)
        unmeasured, measured = not cleared.measured, exact.clearance(q)
        if unmeasured:
            assert keeps_every_damper(qdot, measured), (period, measured.names)
            left, near_left = left + 1, near_left + bool(measured.names)
        if cleared.nearest is not last_nearest:  # measured anew: the exact nearest pair
            in_a_row, last_nearest, refreshed = 0, cleared.nearest, refreshed + unmeasured
            assert (cleared.nearest is None) == (measured.nearest is None), period
            if cleared.nearest is not None and measured.nearest is not None:
                assert cleared.nearest.pair == measured.nearest.pair, period
                # coal's GJK stops within its tolerance, wherever its last call left it
                exact_distance = measured.nearest.distance
                assert cleared.nearest.distance == pytest.approx(exact_distance, abs=1e-6)
        in_a_row += 1
        assert in_a_row <= REMEASURE_PERIODS + 1
        if spell == 0.05:
            slow.append(unmeasured)
        q = q + qdot * 0.001
        qdot = np.where((q < lower) | (q > upper), -qdot, qdot)
        q = np.clip(q, lower, upper)
    print(
        f"{robot}: {left} of 2000 left unmeasured, {near_left} with a pair within influence, "
        f"{np.mean(slow):.2f} of the slow periods; the nearest measured alone {refreshed} times"
    )
    assert near_left >= 200
    assert np.mean(slow) >= 0.5


def test_the_nearest_pairs_witness_points_are_in_the_base_links_frame() -> None:
    """The points a view draws: on a ball put in the base link's frame of a chain whose base is
    not the URDF's root (the Panda from its link 2), as far apart as the pair's distance."""
    model = load_model("panda", base="panda_link2")
    body = RigidBody(model)
    q = np.array(home_position(model))
    tool = body.tool_pose(q)[:3, 3]  # the base link's frame
    centre = [float(tool[0]), float(tool[1]) + 0.12, float(tool[2])]  # clear of the arm
    ball = msgspec.convert(
        {"obstacles": [{"name": "ball", "sphere": 0.05, "position": centre}]}, type=Scene
    ).obstacles
    nearest = CollisionModel(body, ball, self_collision=False).clearance(q).nearest
    assert nearest is not None
    assert nearest.pair.endswith(":ball")
    assert 0.0 < nearest.distance < 0.1
    on_the_ball = float(np.linalg.norm(np.subtract(nearest.second, centre)))
    assert on_the_ball == pytest.approx(0.05, abs=1e-6)
    apart = float(np.linalg.norm(np.subtract(nearest.second, nearest.first)))
    assert apart == pytest.approx(nearest.distance, abs=1e-6)


def test_pairs_leave_out_adjacent_links_and_an_srdfs(tmp_path: Path) -> None:
    model = load_model("panda")
    body = RigidBody(model)
    pairs = set(CollisionModel(body).pair_names)
    assert "panda_link2:panda_link4" in pairs
    assert "panda_link3:panda_link4" not in pairs  # adjacent: they touch at their joint
    assert "panda_link7:panda_hand" not in pairs  # one body: the hand is fixed to link 7
    srdf = tmp_path / "panda.srdf"
    srdf.write_text(
        '<robot name="panda"><disable_collisions link1="panda_link4" link2="panda_link2" '
        'reason="Never"/></robot>'
    )
    disabled = srdf_disabled(srdf)
    fewer = set(CollisionModel(body, disabled=disabled).pair_names)
    assert fewer == pairs - {"panda_link2:panda_link4"}


def test_pairs_left_out_by_a_flag_and_an_srdf_are_named_for_the_recording(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--no-collision-pair leaves a pair out besides an SRDF's; the arm's geometry names the pairs
    it was told to leave out that are its own (what a recording keeps, velkin resim gives again as
    flags); a pair that is not LINK:LINK, or names no link of the chain, is refused in one line."""
    parser = argparse.ArgumentParser()
    add_collision_arguments(parser)
    srdf = tmp_path / "panda.srdf"
    srdf.write_text(
        '<robot name="panda"><disable_collisions link1="panda_link4" link2="panda_link2"/>'
        '<disable_collisions link1="panda_link1" link2="camera_mount"/></robot>'
    )
    flags = [
        "--self-collision",
        "--srdf",
        str(srdf),
        "--no-collision-pair",
        "panda_link1:panda_link5",
    ]
    body = RigidBody(load_model("panda"))
    model = collision_settings(parser.parse_args(flags)).model(body)
    assert model is not None
    assert model.arm.disabled == (("panda_link4", "panda_link2"), ("panda_link1", "panda_link5"))
    left = set(CollisionModel(body).pair_names) - set(model.pair_names)
    assert left == {"panda_link2:panda_link4", "panda_link1:panda_link5"}
    with pytest.raises(SystemExit):
        parser.parse_args(["--no-collision-pair", "panda_link1"])
    typo = parser.parse_args(["--self-collision", "--no-collision-pair", "panda_link1:panda_lnk5"])
    # said before the arm's own pairs are sampled
    monkeypatch.setattr(
        "velkin.robot.collision_shapes.self_pairs", lambda *_, **__: pytest.fail("sampled")
    )
    with pytest.raises(ValueError, match=r"'panda_lnk5' is not one of the chain's links") as error:
        collision_settings(typo).model(body)
    assert "\n" not in str(error.value)
    assert str(error.value).startswith("--no-collision-pair panda_link1:panda_lnk5: ")


def test_a_bad_srdf_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.srdf"
    bad.write_text("<robot><disable_collisions")
    with pytest.raises(ValueError, match=r"^SRDF .*bad\.srdf.*not well-formed") as error:
        srdf_disabled(bad)
    assert "\n" not in str(error.value)
    with pytest.raises(ValueError, match="cannot read it"):
        srdf_disabled(tmp_path / "missing.srdf")


def test_an_obstacle_through_the_fixed_base_is_named() -> None:
    """No motion undoes it, so no pair checks it: the controller warns of it instead."""
    body = RigidBody(load_model("xarm6"))
    through = msgspec.convert({"obstacles": [
        {"name": "table", "box": [1.0, 1.0, 0.04], "position": [0.0, 0.0, 0.05]},
        {"name": "ball", "sphere": 0.05, "position": [0.5, 0.5, 0.5]},
    ]}, type=Scene).obstacles  # fmt: skip
    assert CollisionModel(body, through, self_collision=False).fixed_overlaps() == [
        "link_base:table"
    ]
    assert CollisionModel(body, through[1:], self_collision=False).fixed_overlaps() == []


def test_a_margin_not_under_the_influence_distance_is_refused_before_any_sampling(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    parser = argparse.ArgumentParser()
    add_collision_arguments(parser)
    flags = ["--self-collision", "--collision-margin", "0.2", "--collision-influence", "0.1"]
    monkeypatch.setattr(
        "velkin.robot.collision_shapes.self_pairs", lambda *_, **__: pytest.fail("sampled")
    )
    with pytest.raises(ValueError, match=r"^--collision-margin 0\.2 must be >= 0 and under") as e:
        collision_settings(parser.parse_args(flags)).model(RigidBody(load_model("panda")))
    assert "\n" not in str(e.value)
