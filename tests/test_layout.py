"""The layout shows the architecture: each role imports only the roles below it, and modules and
functions stay small enough to read."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Source folder -> the import name it is installed under (pyproject.toml's package-dir).
FOLDERS = {"services": "velkin", "schemas": "velkin.schemas", "sim": "velkin.sim"}
BASE = {"velkin", "velkin.process"}  # the version, logging and signals: anyone may use them
LIBRARY = {"robot", "schemas"}
PROCESS_ROLES = {"kinematics", "controller", "sim", "recording", "ros2"}
#: role -> the roles it may import (besides itself and BASE).
ALLOWED: dict[str, set[str]] = {
    "schemas": set(),
    "robot": set(),
    "transport": {"schemas"},
    **{role: LIBRARY | {"transport"} for role in PROCESS_ROLES},
    "viewing": LIBRARY | {"transport", "recording"},
    "stack": LIBRARY | {"transport", "viewing"} | PROCESS_ROLES,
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
