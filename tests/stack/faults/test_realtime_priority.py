"""Real-time scheduling of the loop threads (`--rt-priority N`): taken where the OS allows it,
said in the status either way, and never a reason not to run."""

from __future__ import annotations

import logging
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import zenoh
from loaded_session import can_take_sched_fifo
from stacks import ask, start_configured_stack

from velkin.scheduling import take_realtime_priority
from velkin.schemas.sim import JOINT_STATES, Clock
from velkin.stack.launch import Stack, free_loopback_port, velkin_command
from velkin.stack.up import UpConfig
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import alive_tokens, wait_for_services

#: A stack whose loop takes SCHED_FIFO takes the cores from the other worker's tests (and their
#: timing from it): those run alone, after the parallel tests.
alone = pytest.mark.serial

log = logging.getLogger("test")


def fifo_threads(pid: int) -> list[str]:
    """The names of a process's threads under SCHED_FIFO, but Zenoh's own (its shared-memory
    watchdogs run real-time in any process, by Zenoh's choice)."""
    tasks = Path(f"/proc/{pid}/task")
    names = [
        (task / "comm").read_text().strip()
        for task in tasks.iterdir()
        if os.sched_getscheduler(int(task.name)) == os.SCHED_FIFO
    ]
    return [name for name in names if not name.startswith("Watchdog")]


def normal_threads(pid: int) -> list[str]:
    """The names of a process's threads not under SCHED_FIFO."""
    tasks = Path(f"/proc/{pid}/task")
    return [
        (task / "comm").read_text().strip()
        for task in tasks.iterdir()
        if os.sched_getscheduler(int(task.name)) != os.SCHED_FIFO
    ]


def test_no_priority_asked_or_one_out_of_range_is_said_and_nothing_changes() -> None:
    before = os.sched_getscheduler(0)
    assert take_realtime_priority(0, log) == "not asked for (--rt-priority 0)"
    assert "outside 1-99" in (take_realtime_priority(150, log) or "")
    assert os.sched_getscheduler(0) == before


def stack_asking_priority_20(tmp_path: Path, clock: Clock) -> tuple[Stack, UpConfig]:
    """`velkin up --rt-priority 20`'s processes on `clock`, started and ready."""
    return start_configured_stack(
        UpConfig(
            listen=f"tcp/127.0.0.1:{free_loopback_port()}",
            clock=clock,
            rt_priority=20,
            log_dir=tmp_path / "logs",
        )
    )


@alone
@pytest.mark.root
@pytest.mark.skipif(not can_take_sched_fifo(), reason="this user may not take SCHED_FIFO")
def test_a_realtime_stack_runs_its_loop_path_under_sched_fifo(tmp_path: Path) -> None:
    stack, config = stack_asking_priority_20(tmp_path, "realtime")
    with stack, open_session(config.options) as session:
        ok, sim = ask(session, config.namespace, "sim/status", {})
        assert ok
        ok, controller = ask(session, config.namespace, "controller/status", {})
        assert ok
        pids = {child.name: child.process.pid for child in stack.children}
        assert (sim["rt_priority"], sim["rt_note"]) == (20, None)
        assert (controller["loop"]["rt_priority"], controller["loop"]["rt_note"]) == (20, None)
        # every thread of the three processes on the loop's path (Zenoh's that carry its
        # messages too: the loop alone real-time still starved behind them), none elsewhere
        for name in ("sim", "controller", "kinematics"):
            assert normal_threads(pids[name]) == [], name
        assert not fifo_threads(pids["router"])


@pytest.mark.root
@pytest.mark.skipif(not can_take_sched_fifo(), reason="this user may not take SCHED_FIFO")
def test_a_lockstep_stack_takes_no_real_time_priority(tmp_path: Path) -> None:
    """A lockstep loop has no time to keep and runs as fast as the cores allow: under SCHED_FIFO
    it would take them from every process at normal priority. `up --rt-priority 20` (its default)
    gives the priority on the realtime clock only, and the simulator refuses it in lockstep."""
    stack, config = stack_asking_priority_20(tmp_path, "lockstep")
    with stack, open_session(config.options) as session:
        ok, sim = ask(session, config.namespace, "sim/status", {})
        assert ok
        pids = {child.name: child.process.pid for child in stack.children}
        assert sim["rt_priority"] == 0
        for name in ("sim", "controller", "kinematics", "router"):
            assert not fifo_threads(pids[name]), name
    with Stack(config.options, log_dir=tmp_path / "alone") as alone:  # asked for it directly
        endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        options = ZenohOptions(namespace="alone", connect=(endpoint,))
        alone.start_router(endpoint)
        command = velkin_command("sim", "--clock", "lockstep", "--rt-priority", "20")
        alone.start_command("sim", [*command, *options.to_flags()])
        with open_session(options) as session:
            wait_for_services(session, "alone", ["sim"], timeout_s=30.0)
            ok, status = ask(session, "alone", "sim/status", {})
        assert ok
        assert status["rt_priority"] == 0
        assert "not taken on the lockstep clock" in status["rt_note"]


@pytest.mark.root  # setpriv drops the right from the bounding set: CAP_SETPCAP
def test_without_the_right_the_simulator_says_so_and_keeps_time(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace="rt", connect=(endpoint,))
    no_nice = ["setpriv", "--inh-caps", "-sys_nice", "--bounding-set", "-sys_nice"]
    with Stack(options, log_dir=tmp_path) as stack:
        stack.start_router(endpoint)
        command = velkin_command(
            "sim", "--clock", "realtime", "--rt-priority", "20", *options.to_flags()
        )
        stack.start_command("sim", [*no_nice, *command])
        with open_session(options) as session:
            # a listener (until the session closes), so that the paced loop starts at once: it
            # waits for one, up to 5 s
            session.declare_subscriber(JOINT_STATES.key_in("rt"), lambda _: None)
            wait_for_services(session, "rt", ["sim"], timeout_s=30.0)
            status = status_after_a_while(session)
    assert status["rt_priority"] == 0
    assert "refused" in status["rt_note"]
    assert status["periods"] > 0, "it runs at normal priority"


def status_after_a_while(session: zenoh.Session) -> dict[str, Any]:
    """The status once the paced loop runs."""
    deadline = time.monotonic() + 20.0
    while True:
        ok, status = ask(session, "rt", "sim/status", {})
        assert ok
        if status["periods"] > 0 or time.monotonic() > deadline:
            return dict(status)
        time.sleep(0.1)


@alone
@pytest.mark.root
@pytest.mark.skipif(not can_take_sched_fifo(), reason="this user may not take SCHED_FIFO")
def test_a_recorder_asked_for_a_priority_records_under_it_and_one_not_asked_is_niced(
    tmp_path: Path,
) -> None:
    """`velkin record --rt-priority N`, for a machine with other real-time work (above which a
    recorder at normal priority starves: benchmarks/recording_load.py); without it, nice 10."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace="rt", connect=(endpoint,))
    other = replace(options, namespace="rt2")  # one recorder a namespace
    with Stack(options, log_dir=tmp_path) as stack, open_session(options) as session:
        stack.start_router(endpoint)
        output = ["--output", str(tmp_path / "a.mcap")]
        fifo = stack.start("fifo", "record", *output, "--rt-priority", "5")
        output = ["--output", str(tmp_path / "b.mcap"), *other.to_flags()]
        niced = stack.start("niced", "record", *output, zenoh_flags=False)
        deadline = time.monotonic() + 30.0
        for namespace in ("rt", "rt2"):
            while not alive_tokens(session, namespace, "recorder", timeout_s=1.0):
                assert time.monotonic() < deadline, f"no recorder came up under {namespace}"
        assert normal_threads(fifo.process.pid) == [], "every thread, the writer's and Zenoh's"
        assert os.sched_getparam(fifo.process.pid).sched_priority == 5
        assert fifo_threads(niced.process.pid) == []
        assert os.getpriority(os.PRIO_PROCESS, niced.process.pid) == 10
