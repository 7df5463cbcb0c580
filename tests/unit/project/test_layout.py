"""The layout shows the architecture: each role imports only the roles below it, and modules and
functions stay small enough to read."""

from __future__ import annotations

import ast
import functools
import graphlib
import re
from pathlib import Path

import pytest
from paths import REPO

from velkin.cli import COMMANDS

ROOT = REPO
#: Source folder -> the import name it is installed under (pyproject.toml's package-dir).
FOLDERS = {"services": "velkin", "schemas": "velkin.schemas", "sim": "velkin.sim"}
BASE = {"velkin", "velkin.process", "velkin.scheduling"}  # version, logging, signals, priority
LIBRARY = {"robot", "schemas"}
PROCESS_ROLES = {"kinematics", "controller", "sim", "recording", "ros2"}
#: role -> the roles it may import (besides itself and BASE).
ALLOWED: dict[str, set[str]] = {
    "schemas": set(),
    "robot": set(),
    "transport": {"schemas"},
    **{role: LIBRARY | {"transport"} for role in PROCESS_ROLES},
    "viewing": LIBRARY | {"transport", "recording"},
    "clients": LIBRARY | {"transport"},
    "stack": LIBRARY | {"transport", "viewing"} | PROCESS_ROLES,
    # the scenarios start stacks (velkin.stack) and measure what runs on them; never the reverse
    "scenarios": LIBRARY | {"transport", "viewing", "stack"} | PROCESS_ROLES,
    "cli": set(),
}
#: The controller's network-free modules: a test can run them without Zenoh.
NETWORK_FREE = {
    "velkin.controller.pid_law",
    "velkin.controller.reference_limits",
    "velkin.controller.pid",
}
MAX_MODULE_LINES = 300
MAX_FUNCTION_LINES = 50


def modules() -> dict[str, Path]:
    """Every module of the package, by its import name."""
    found = {}
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join([package, *parts])] = path
    return found


def role(module: str) -> str:
    """The role a module plays: the sub-package right under `velkin`, or `cli`."""
    parts = module.split(".")
    return "base" if module in BASE else parts[1] if len(parts) > 1 else "base"


def velkin_imports(path: Path) -> set[str]:
    """Every velkin module a file imports, at the top or inside a function."""
    imported = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("velkin"):
            imported.add(node.module)
        elif isinstance(node, ast.Import):
            imported |= {a.name for a in node.names if a.name.startswith("velkin")}
    return imported


def test_the_three_folders_hold_every_role() -> None:
    roles = {role(m) for m in modules()} - {"base"}
    assert roles == set(ALLOWED)


@pytest.mark.parametrize("module", sorted(modules()))
def test_no_module_imports_a_role_above_its_own(module: str) -> None:
    own = role(module)
    allowed = {"base"} if own == "base" else ALLOWED[own] | {own, "base"}
    wrong = sorted(i for i in velkin_imports(modules()[module]) if role(i) not in allowed)
    assert wrong == [], f"{module} ({own}) may import only {sorted(allowed)}"


@pytest.mark.parametrize("module", sorted(NETWORK_FREE))
def test_the_controllers_core_runs_without_a_network(module: str) -> None:
    tree = ast.parse(modules()[module].read_text(encoding="utf-8"))
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not {i for i in imported if i == "zenoh" or i.startswith("velkin.transport")}


@pytest.mark.parametrize("module", sorted(modules()))
def test_modules_are_small_or_say_why(module: str) -> None:
    text = modules()[module].read_text(encoding="utf-8")
    lines = text.count("\n")
    assert lines <= MAX_MODULE_LINES or "Long because" in text[:2000], (
        f"{module} has {lines} lines: split it, or say at its top why it is long"
    )


@pytest.mark.parametrize("module", sorted(module for module, _ in COMMANDS.values()))
def test_a_commands_help_carries_no_developers_note(module: str) -> None:
    """A command module's docstring is its `--help`: a note on why it is long is a comment."""
    docstring = ast.get_docstring(ast.parse(modules()[module].read_text(encoding="utf-8"))) or ""
    assert "Long because" not in docstring, f"{module}: move the note out of the docstring"


#: Flags of the same name that set different things in different commands (each is still
#: declared once per thing it sets).
DISTINCT_FLAGS = {
    "--listen": "the router's endpoint (up, demo) against a peer's own (the Zenoh flags)",
    "--output": "each command writes its own file",
    "--output-dir": "each command writes its own files",
    "--timeout-s": "how long a client waits for a reply (call, ps) or a stack to stop (down)",
    "--speed": "replay's time factor against teleop's tool speed",
    "--spawn": "the viewer opens a window; the demo has its viewer open one",
    "--namespace": "a live session's (the Zenoh flags) against a recording's (foxglove-layout)",
    # up passes it to `velkin foxglove`, whose module loads foxglove-sdk: not for up to import
    "--foxglove-control": "up starts the Foxglove server with it",
}


def flag_declarations() -> dict[str, list[str]]:
    """Each `--flag` given to add_argument as a literal, and the modules that declare it."""
    found: dict[str, list[str]] = {}
    for module, path in modules().items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "add_argument"
                and node.args
                and isinstance(node.args[0], ast.Constant)
                and str(node.args[0].value).startswith("--")
            ):
                found.setdefault(str(node.args[0].value), []).append(module)
    return found


def test_each_flag_is_declared_in_one_place() -> None:
    """A flag several commands take is declared once, by a helper they share (the Zenoh flags,
    --clock, --profile, ...), so that its help and default cannot drift apart."""
    twice = {
        flag: where
        for flag, where in flag_declarations().items()
        if len(where) > 1 and flag not in DISTINCT_FLAGS
    }
    assert twice == {}


@pytest.mark.parametrize("module", sorted(modules()))
def test_functions_stay_under_fifty_lines(module: str) -> None:
    tree = ast.parse(modules()[module].read_text(encoding="utf-8"))
    long = [
        f"{node.name} ({node.end_lineno - node.lineno + 1} lines)"
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and node.end_lineno is not None
        and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES
    ]
    assert long == []


# Each package's docstring lists what it holds, a line each: a newcomer finds a module from there.

#: A line of a package's docstring that lists one of its parts: `- name.py: what it holds` (the
#: name may be in backticks).
LISTED_PART = re.compile(r"^- `?([^\s`]+)`?: ")
#: Packages whose docstring may lag their modules: none.
PACKAGES_IN_TRANSITION: set[str] = set()


def packages() -> dict[str, Path]:
    """Every package of velkin (a folder with an __init__.py), by its import name."""
    return {name: path.parent for name, path in modules().items() if path.name == "__init__.py"}


def package_parts(folder: Path) -> set[str]:
    """What a package holds: its modules (`name.py`) and its sub-packages (`name/`)."""
    parts = {p.name for p in folder.glob("*.py") if p.name != "__init__.py"}
    return parts | {f"{p.name}/" for p in folder.iterdir() if (p / "__init__.py").is_file()}


def listed_parts(folder: Path) -> set[str]:
    """The parts a package's docstring lists, a line each (LISTED_PART)."""
    docstring = ast.get_docstring(ast.parse((folder / "__init__.py").read_text("utf-8"))) or ""
    found = (LISTED_PART.match(line.strip()) for line in docstring.splitlines())
    return {match.group(1) for match in found if match}


@pytest.mark.parametrize("package", sorted(set(packages()) - PACKAGES_IN_TRANSITION))
def test_each_package_docstring_lists_its_modules(package: str) -> None:
    folder = packages()[package]
    held, listed = package_parts(folder), listed_parts(folder)
    assert not held - listed, (
        f"{(folder / '__init__.py').relative_to(ROOT)}'s docstring does not list "
        f"{sorted(held - listed)}: add a line `- name.py: what it holds` (`- name/: ...` for a "
        "sub-package) for each"
    )
    assert not listed - held, f"{package}'s docstring lists {sorted(listed - held)}: not there"


# One owner for each name: no two modules import each other, and a name is imported from the
# module that defines it, never through one that only imports it (there are no old users to keep).

#: Modules allowed to re-export what they import: none.
REEXPORTS_IN_TRANSITION: set[str] = set()
IMPORTERS = ("services", "schemas", "sim", "tests", "benchmarks")


def top_level(nodes: list[ast.stmt]) -> list[ast.AST]:
    """A module's statements, with those inside its top-level if/try/with blocks."""
    found: list[ast.AST] = []
    for node in nodes:
        found.append(node)
        if isinstance(node, ast.If | ast.Try | ast.With):
            inner = [*node.body, *getattr(node, "orelse", []), *getattr(node, "finalbody", [])]
            inner += [s for h in getattr(node, "handlers", []) for s in h.body]
            found += top_level(inner)
    return found


def names_bound(path: Path) -> tuple[set[str], set[str]]:
    """The names a module defines at its top level, and those it imports there."""
    defined: set[str] = set()
    imported: set[str] = set()
    for node in top_level(ast.parse(path.read_text(encoding="utf-8")).body):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            defined.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign | ast.AugAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            defined |= {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
        elif isinstance(node, ast.Import | ast.ImportFrom):
            imported |= {(a.asname or a.name).split(".")[0] for a in node.names}
    return defined, imported - defined


@functools.cache
def all_names_bound() -> dict[str, tuple[set[str], set[str]]]:
    """names_bound of every module, by its import name."""
    return {m: names_bound(p) for m, p in modules().items()}


def reexported_imports(path: Path) -> list[str]:
    """Each `from velkin.M import name` of a file where M only imports `name` from elsewhere."""
    found, bound, known = [], all_names_bound(), set(all_names_bound())
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not isinstance(node, ast.ImportFrom) or node.module not in bound:
            continue
        if node.module in REEXPORTS_IN_TRANSITION:
            continue
        only_imported = bound[node.module][1]
        found += [
            f"{path.relative_to(ROOT)}:{node.lineno} imports {a.name} from {node.module}"
            for a in node.names
            if a.name in only_imported and f"{node.module}.{a.name}" not in known
        ]
    return found


def test_names_are_imported_from_the_module_that_defines_them() -> None:
    files = sorted(p for folder in IMPORTERS for p in (ROOT / folder).rglob("*.py"))
    found = [line for path in files for line in reexported_imports(path)]
    assert found == [], "import each from the module that defines it:\n" + "\n".join(found)


def imported_modules(path: Path, known: set[str]) -> set[str]:
    """The velkin modules a file imports (`from velkin.P import m` of a module counts m)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module in known:
            found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names} & known
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names} & known
    return found


def test_the_imports_run_in_no_circle() -> None:
    known = set(modules())
    graph = {m: imported_modules(p, known) - {m} for m, p in modules().items()}
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as error:
        pytest.fail(f"modules that import each other, round a circle: {' -> '.join(error.args[1])}")
