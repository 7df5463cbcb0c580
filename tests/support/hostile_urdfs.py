"""Hostile URDFs for the tests: a valid three-joint arm with meshes, and seeded mutations of it
(values, sizes, mesh paths, structures). A test's sentinel file sits outside the URDF's folder,
and the path mutations name it: its unique bytes must never turn up in anything a reader writes.
Also the helpers that load them (in this process, or a velkin process) and read the refusal.
"""

from __future__ import annotations

import functools
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from peak_rss import own_peak_kib

from velkin.robot.catalog import loadable_urdf
from velkin.robot.meshes import mesh_filenames
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import RobotChoice
from velkin.sim.physics import Physics
from velkin.stack.launch import free_loopback_port, velkin_command

#: The sentinel's unique bytes: an ASCII STL (a reader that takes it would embed it whole).
SENTINEL_NAME = "velkin-sentinel-7f3c9e21"
SENTINEL_STL = (
    f"solid {SENTINEL_NAME}\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n"
    f"   vertex 1 0 0\n   vertex 0 1 0\n  endloop\n endfacet\nendsolid {SENTINEL_NAME}\n"
)
MESH_STL = "solid part\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 0.1 0 0\n" + (
    "   vertex 0 0.1 0\n  endloop\n endfacet\nendsolid part\n"
)


def inertial(mass: str = "1", inertia: str = "0.01 0 0 0.01 0 0.01", xyz: str = "0 0 0") -> str:
    ixx, ixy, ixz, iyy, iyz, izz = inertia.split(" ")
    return (
        f'<inertial><origin xyz="{xyz}" rpy="0 0 0"/><mass value="{mass}"/>'
        f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/>'
        "</inertial>"
    )


def link(name: str, mesh: str = "meshes/part.stl", body: str | None = None) -> str:
    visual = (
        f'<visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="{mesh}" '
        'scale="1 1 1"/></geometry></visual>'
    )
    return f'<link name="{name}">{inertial() if body is None else body}{visual}</link>'


def joint(
    name: str,
    parent: str,
    child: str,
    *,
    kind: str = "revolute",
    limit: str = 'lower="-1" upper="1" effort="10" velocity="2"',
    axis: str = "0 0 1",
    xyz: str = "0 0 0.1",
) -> str:
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="0 0 0"/><axis xyz="{axis}"/><limit {limit}/>'
        '<dynamics damping="0.1" friction="0"/></joint>'
    )


def arm(*, links: dict[str, str] | None = None, joints: dict[str, str] | None = None) -> str:
    """base -> l1 -> l2 -> l3 (three revolute joints) -> tool (fixed), every link with an
    inertial and a mesh; `links`/`joints` replace the named ones' XML."""
    names = ["base", "l1", "l2", "l3"]
    parts = {n: link(n) for n in names} | {"tool": '<link name="tool"/>'}
    parts |= links or {}
    chain = {f"j{i}": joint(f"j{i}", names[i - 1], names[i]) for i in (1, 2, 3)}
    chain["tip"] = joint("tip", "l3", "tool", kind="fixed")
    chain |= joints or {}
    return f'<?xml version="1.0"?>\n<robot name="hostile">{"".join(parts.values())}' + (
        f"{''.join(chain.values())}</robot>\n"
    )


def write_arm_folder(folder: Path) -> Path:
    """folder/meshes/part.stl for the arm's meshes; folder made if need be."""
    (folder / "meshes").mkdir(parents=True, exist_ok=True)
    (folder / "meshes" / "part.stl").write_text(MESH_STL)
    return folder


@dataclass(frozen=True)
class Case:
    """One hostile URDF: what it is, and its text (given the sentinel's absolute path)."""

    label: str
    text: Callable[[Path], str]
    link: Path | None = None  # a symlink in the URDF's folder to the sentinel, at this name


BAD_NUMBERS = ["nan", "NaN", "inf", "-inf", "1e400", "-1e400", "abc", "1_0", "0x10", "", "1e308"]
VALUE_SLOTS: list[tuple[str, Callable[[str], str]]] = [
    ("joint origin", lambda v: arm(joints={"j2": joint("j2", "l1", "l2", xyz=f"0 {v} 0.1")})),
    ("joint axis", lambda v: arm(joints={"j2": joint("j2", "l1", "l2", axis=f"0 0 {v}")})),
    (
        "joint lower",
        lambda v: arm(joints={"j3": joint("j3", "l2", "l3", limit=f'lower="{v}" upper="1"')}),
    ),
    (
        "joint effort",
        lambda v: arm(
            joints={"j3": joint("j3", "l2", "l3", limit=f'lower="-1" upper="1" effort="{v}"')}
        ),
    ),
    (
        "joint velocity",
        lambda v: arm(
            joints={"j1": joint("j1", "base", "l1", limit=f'lower="-1" upper="1" velocity="{v}"')}
        ),
    ),
    ("link mass", lambda v: arm(links={"l2": link("l2", body=inertial(mass=v))})),
    (
        "link inertia",
        lambda v: arm(links={"l3": link("l3", body=inertial(inertia=f"{v} 0 0 0.01 0 0.01"))}),
    ),
    ("inertial origin", lambda v: arm(links={"l1": link("l1", body=inertial(xyz=f"{v} 0 0"))})),
    (
        "visual origin",
        lambda v: arm().replace('<visual><origin xyz="0 0 0"', f'<visual><origin xyz="0 {v} 0"', 1),
    ),
    ("mesh scale", lambda v: arm().replace('scale="1 1 1"', f'scale="1 {v} 1"', 1)),
    ("damping", lambda v: arm().replace('damping="0.1"', f'damping="{v}"', 1)),
]


def _chain(count: int, *, kind: str = "revolute") -> str:
    """A chain of `count` joints, base -> c1 -> ... -> c<count>."""
    links = "".join(f'<link name="c{i}"/>' for i in range(1, count + 1))
    joints = "".join(
        joint(f"q{i}", "base" if i == 1 else f"c{i - 1}", f"c{i}", kind=kind)
        for i in range(1, count + 1)
    )
    return f'<robot name="long"><link name="base"/>{links}{joints}</robot>'


def _wide(count: int) -> str:
    """Two revolute joints, and `count` fixed leaves hung on the base."""
    leaves = "".join(f'<link name="leaf{i}"/>' for i in range(count))
    fixed = "".join(joint(f"f{i}", "base", f"leaf{i}", kind="fixed") for i in range(count))
    return arm().replace("</robot>", f"{leaves}{fixed}</robot>")


def _nested(depth: int) -> str:
    return arm().replace("</robot>", "<a>" * depth + "</a>" * depth + "</robot>")


LAUGHS = (
    '<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol">'
    + "".join(f'<!ENTITY lol{i} "{("&lol" + str(i - 1) + ";") * 10}">' for i in range(1, 10))
    + "]>"
).replace("&lol0;", "&lol;")

STRUCTURES: list[tuple[str, Callable[[Path], str]]] = [
    ("chain of 70 revolute joints", lambda _s: _chain(70)),
    ("chain of 10,000 revolute joints", lambda _s: _chain(10_000)),
    ("chain of 600 fixed joints", lambda _s: _chain(600, kind="fixed")),
    ("wide tree of 5,000 leaves", lambda _s: _wide(5_000)),
    ("XML nested 100,000 deep", lambda _s: _nested(100_000)),
    ("cycle", lambda _s: arm(joints={"tip": joint("tip", "l3", "base", kind="fixed")})),
    ("duplicate link", lambda _s: arm(links={"tool": '<link name="l1"/><link name="tool"/>'})),
    ("duplicate joint", lambda _s: arm(joints={"j3": joint("j2", "l2", "l3")})),
    ("missing parent link", lambda _s: arm(joints={"j2": joint("j2", "nowhere", "l2")})),
    ("joint onto itself", lambda _s: arm(joints={"j3": joint("j3", "l3", "l3")})),
    ("URDF of 5 MiB", lambda _s: arm().replace("</robot>", f"<!-- {'x' * (5 << 20)} --></robot>")),
    ("name of 1 MiB", lambda _s: arm().replace('name="j2"', f'name="{"j" * (1 << 20)}"')),
    ("billion laughs", lambda _s: LAUGHS + "<robot name='lol'>&lol9;</robot>"),
    (
        "external entity",
        lambda s: (
            f'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file://{s}">]>'
            + arm().split("\n", 1)[1].replace('name="hostile"', 'name="&x;"')
        ),
    ),
    ("not XML", lambda _s: "<robot><link name='a'>"),
]


def _mesh_case(filename: Callable[[Path], str]) -> Callable[[Path], str]:
    return lambda s: arm(links={"l2": link("l2", mesh=filename(s))})


PATHS: list[Case] = [
    Case("package:// with ..", _mesh_case(lambda s: "package://../" * 12 + str(s).lstrip("/"))),
    Case("package://pkg/ with ..", _mesh_case(lambda s: "package://meshes/" + "../" * 12 + str(s))),
    Case("absolute path", _mesh_case(str)),
    Case("file:// absolute", _mesh_case(lambda s: f"file://{s}")),
    Case("relative ..", _mesh_case(lambda s: "../" * 12 + str(s).lstrip("/"))),
    Case("symlink out", _mesh_case(lambda _s: "meshes/out.stl"), link=Path("meshes/out.stl")),
    Case("character references", _mesh_case(lambda s: str(s).replace("/", "&#47;"))),
    Case(
        "texture",
        lambda s: arm().replace(
            "</visual>", f'<material name="m"><texture filename="{s}"/></material></visual>', 1
        ),
    ),
]


def _valued(make: Callable[[str], str], value: str, _sentinel: Path) -> str:
    return make(value)


def value_cases() -> list[Case]:
    """Every slot with every bad number, plus the ones a slot refuses of its own."""
    cases = [
        Case(f"{slot} = {value!r}", functools.partial(_valued, make, value))
        for slot, make in VALUE_SLOTS
        for value in BAD_NUMBERS
    ]
    specific = [
        ("joint effort", "-100"),
        ("joint effort", "0"),
        ("joint velocity", "0"),
        ("link mass", "0"),
        ("link mass", "-1"),
        ("link inertia", "-0.01"),
        ("link inertia", "0.05"),  # ixx > iyy + izz: no such body
        ("joint axis", "0 0"),
        ("damping", "-1"),
    ]
    slots = dict(VALUE_SLOTS)
    cases += [
        Case(f"{slot} = {value!r}", functools.partial(_valued, slots[slot], value))
        for slot, value in specific
    ]
    cases.append(
        Case(
            "lower > upper",
            lambda _s: arm(joints={"j1": joint("j1", "base", "l1", limit='lower="1" upper="-1"')}),
        )
    )
    cases.append(
        Case("zero axis", lambda _s: arm(joints={"j1": joint("j1", "base", "l1", axis="0 0 0")}))
    )
    return cases


def all_cases() -> list[Case]:
    """Every hostile URDF: values, structures and sizes, mesh paths."""
    return [*value_cases(), *(Case(label, make) for label, make in STRUCTURES), *PATHS]


NUMERIC = re.compile(
    r'\b(xyz|rpy|value|ixx|ixy|ixz|iyy|iyz|izz|lower|upper|effort|velocity|damping|scale)="([^"]*)"'
)
FUZZ_VALUES = [*BAD_NUMBERS, "-1", "0", "1e-300", "1e30", "-0.5", "1 2", "1 2 3 4", "2"]


def fuzzed(seed: int, count: int) -> list[Case]:
    """`count` URDFs, each the arm with one to three random mutations (seeded): a value, a mesh
    path, or a structure (a chain or tree grown on the tool, a link or joint repeated or gone)."""
    rng = random.Random(seed)
    seeds = [rng.getrandbits(32) for _ in range(count)]
    return [
        Case(f"fuzz {seed}/{n}", functools.partial(_mutated, case)) for n, case in enumerate(seeds)
    ]


def _mutated(seed: int, sentinel: Path) -> str:
    rng = random.Random(seed)
    text = arm()
    for _ in range(rng.randint(1, 3)):
        kind = rng.choice(["value", "value", "value", "path", "structure"])
        if kind == "value":
            matches = list(NUMERIC.finditer(text))
            match = rng.choice(matches)
            parts = match.group(2).split(" ")
            plausible = [repr(rng.uniform(-2, 2)), repr(10 ** rng.uniform(-6, 3))]
            pool = FUZZ_VALUES if rng.random() < 0.5 else plausible  # half of them may load
            parts[rng.randrange(len(parts))] = rng.choice(pool)
            new = f'{match.group(1)}="{" ".join(parts)}"'
            text = text[: match.start()] + new + text[match.end() :]
        elif kind == "path":
            mesh = rng.choice(PATHS).text(sentinel)
            text = text.replace('filename="meshes/part.stl"', _first_mesh(mesh), 1)
        else:
            text = _grown(rng, text)
    return text


def _first_mesh(text: str) -> str:
    found = re.search(r'filename="[^"]*"', text.replace('filename="meshes/part.stl"', "", 3))
    return found.group(0) if found else 'filename="meshes/part.stl"'


def _grown(rng: random.Random, text: str) -> str:
    """text with a random structure: a chain or leaves on the tool, or an element repeated or
    removed."""
    choice = rng.randrange(4)
    elements = re.findall(r"<(?:link|joint) name=.*?</(?:link|joint)>", text)
    if choice == 0:
        count = rng.choice([2, 60, 70, 300, 3000])
        kind = rng.choice(["revolute", "fixed"])
        names = ["tool", *(f"g{i}" for i in range(count))]
        added = "".join(f'<link name="{n}"/>' for n in names[1:]) + "".join(
            joint(f"gj{i}", names[i], names[i + 1], kind=kind) for i in range(count)
        )
        return text.replace("</robot>", added + "</robot>")
    if choice == 1:
        count = rng.choice([10, 1000, 5000])
        leaves = "".join(f'<link name="w{i}"/>' for i in range(count))
        fixed = "".join(joint(f"wj{i}", "tool", f"w{i}", kind="fixed") for i in range(count))
        return text.replace("</robot>", leaves + fixed + "</robot>")
    if choice == 2 and elements:
        return text.replace("</robot>", rng.choice(elements) + "</robot>")
    return text.replace(rng.choice(elements), "", 1) if elements else text


#: The longest refusal line: enough to name the element and the rule, never the whole input.
MAX_LINE_CHARS = 600


def load(folder: Path, text: str) -> RobotChoice:
    """The URDF text written to folder/arm.urdf (beside meshes/part.stl), chosen as a robot."""
    write_arm_folder(folder)
    path = folder / "arm.urdf"
    path.write_text(text, encoding="utf-8")
    return RobotChoice(robot=str(path))


def refusal(choice: RobotChoice) -> str:
    """The one line a URDF that cannot be used is refused with, at load."""
    with pytest.raises((ValueError, FileNotFoundError)) as caught:
        choice.model()
    line = str(caught.value)
    assert "\n" not in line, line[:2000]
    assert 0 < len(line) <= MAX_LINE_CHARS, line[:2000]
    return line


#: What pybullet's module prints to stderr when it is imported: not velkin's, and not an error.
PYBULLET_BANNER = "pybullet build time:"


def error_lines(stderr: str) -> list[str]:
    """The lines a process wrote to stderr, pybullet's banner left out."""
    return [line for line in stderr.strip().splitlines() if not line.startswith(PYBULLET_BANNER)]


def run_one(*words: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    """`velkin WORDS...` on a loopback port of its own; killed (and the test failed) if it is
    still running at timeout_s, as a process that accepted a bad URDF would be."""
    port = free_loopback_port()
    command = velkin_command(
        *words, "--listen", f"tcp/127.0.0.1:{port}", "--connect", f"tcp/127.0.0.1:{port}"
    )
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env={**os.environ, "CI": "true"},
    )
    try:
        out, err = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.communicate()
        pytest.fail(f"velkin {words[0]} still ran after {timeout_s} s")
    return subprocess.CompletedProcess(command, process.returncode, out, err)


def load_everything(path: Path) -> dict[str, object]:
    """What the shared loader, the simulator's physics and the controller's rigid-body model
    (Pinocchio's parser) make of one URDF: `ok` (with every mesh path pybullet gets), `refused`
    (the one line), or `crash` (anything else)."""
    start = time.monotonic()
    try:
        model = RobotChoice(robot=str(path)).model()
        meshes = mesh_filenames(loadable_urdf(model))
        Physics(model).close()
        RigidBody(model).close()
        outcome: dict[str, object] = {"outcome": "ok", "meshes": meshes}
    except (ValueError, FileNotFoundError) as error:
        outcome = {"outcome": "refused", "line": str(error)}
    except BaseException as error:  # what the fuzz looks for
        outcome = {"outcome": "crash", "line": f"{type(error).__name__}: {error}"[:2000]}
    return {"path": str(path), "seconds": time.monotonic() - start, **outcome}


def main(paths: list[str]) -> None:
    """Load each URDF in this process, a JSON line each; last, how much the process grew."""
    RobotChoice(robot="rrbot").model()  # the imports and the first load: the start-up
    baseline = own_peak_kib()  # not ru_maxrss: it counts the peak of pytest, which forked this
    for path in paths:
        print(json.dumps(load_everything(Path(path))), flush=True)
    grown = own_peak_kib() - baseline
    print(json.dumps({"grown_kib": grown}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
