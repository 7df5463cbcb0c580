"""The suite's layout and its shared fixtures. tests/unit/<package>/ holds the network-free tests
of each package (Zenoh sessions in this process at most), tests/stack/<subject>/ the tests that
start real processes (marked `stack`), tests/support/ the helpers both use."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from stacks import (
    loopback_config,
)

from velkin.stack.launch import free_loopback_port

TESTS = Path(__file__).resolve().parent

#: What a test module uses to start real processes, and the fixtures that start them: a test
#: under tests/unit/ that has one of these belongs under tests/stack/.
PROCESS_STARTERS = frozenset(
    {
        "subprocess",
        "velkin_command",
        "run_velkin",
        "run_scenario_json",
        "start_up_stack",
        "start_observed_stack",
        "start_configured_stack",
        "background_up",
        "Stack",
    }
)
STACK_FIXTURES = frozenset({"demo_run", "recorded", "lockstep_stack", "stack_session"})
#: The session-wide runs: under `pytest -n` (pytest-xdist, `--dist loadgroup`) every test that
#: reads one goes to the same worker, so that each runs once.
SHARED_RUNS = ("demo_run", "recorded")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark every test under tests/stack/ `stack`, refuse a test under tests/unit/ that starts
    processes, skip what needs root where the suite is not root, and group the tests for
    pytest-xdist (`--dist loadgroup --no-loadscope-reorder`): a module's tests on one worker (its
    module-wide stack starts once), the readers of a session-wide run together, and, under
    xdist, the groups with slow tests first and the network-free ones last, so that the workers
    end together."""
    root = os.geteuid() == 0
    group_of: dict[str, str] = {}
    for item in items:
        fixtures = getattr(item, "fixturenames", ())
        shared = [name for name in SHARED_RUNS if name in fixtures]
        group_of[item.nodeid] = shared[0] if shared else item.nodeid.split("::")[0]
        item.add_marker(pytest.mark.xdist_group(group_of[item.nodeid]))
        folder = item.path.resolve().relative_to(TESTS).parts[0]
        if folder == "stack":
            item.add_marker(pytest.mark.stack)
        else:
            module = getattr(item, "module", None)
            starts = module is not None and not PROCESS_STARTERS.isdisjoint(vars(module))
            if starts or not STACK_FIXTURES.isdisjoint(fixtures):
                raise pytest.UsageError(f"{item.nodeid} starts processes: move it to tests/stack/")
        if item.get_closest_marker("root") is not None and not root:
            item.add_marker(pytest.mark.skip(reason="needs root (CI runs it as root)"))
    rank: dict[str, int] = {}
    for item in items:
        weight = (
            0 if item.get_closest_marker("slow") else 1 if item.get_closest_marker("stack") else 2
        )
        group = group_of[item.nodeid]
        rank[group] = min(rank.get(group, 2), weight)
    if os.environ.get("PYTEST_XDIST_WORKER"):  # one at a time, the suite keeps its order
        items.sort(key=lambda item: rank[group_of[item.nodeid]])


@pytest.fixture
def session_pair() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """Two Zenoh sessions in this process, one listening on a free loopback port, one connected."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    with (
        zenoh.open(loopback_config(listen=[endpoint])) as server,
        zenoh.open(loopback_config(connect=[endpoint])) as client,
    ):
        yield server, client


@pytest.fixture
def namespace(request: pytest.FixtureRequest) -> str:
    """A namespace of this test's own."""
    return "test_" + "".join(c if c.isalnum() else "_" for c in request.node.name)[:40]
