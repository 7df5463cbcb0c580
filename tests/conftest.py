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


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark every test under tests/stack/ `stack`, refuse a test under tests/unit/ that starts
    processes, and skip what needs root where the suite is not root."""
    root = os.geteuid() == 0
    for item in items:
        folder = item.path.resolve().relative_to(TESTS).parts[0]
        if folder == "stack":
            item.add_marker(pytest.mark.stack)
        else:
            module = getattr(item, "module", None)
            starts = module is not None and not PROCESS_STARTERS.isdisjoint(vars(module))
            if starts or not STACK_FIXTURES.isdisjoint(getattr(item, "fixturenames", ())):
                raise pytest.UsageError(f"{item.nodeid} starts processes: move it to tests/stack/")
        if item.get_closest_marker("root") is not None and not root:
            item.add_marker(pytest.mark.skip(reason="needs root (CI runs it as root)"))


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
