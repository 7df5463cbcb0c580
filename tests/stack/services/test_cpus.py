"""`--cpus LIST` (every process of a stack) and `velkin up --loop-cpu N`: the CPUs a process's
threads run on, parsed with one-line refusals and taken by every thread, those up at the time and
those started after."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from stacks import ask, start_configured_stack

from velkin.scheduling import cpu_list, cpu_text
from velkin.stack.launch import free_loopback_port, velkin_command
from velkin.stack.up import UpConfig, one_cpu
from velkin.transport.session import open_session

ALLOWED = os.sched_getaffinity(0)


def test_a_cpu_list_reads_as_taskset_writes_it_and_names_what_it_refuses() -> None:
    first = min(ALLOWED)
    assert cpu_list(str(first)) == {first}
    assert cpu_list(cpu_text(ALLOWED)) == ALLOWED
    assert cpu_text(frozenset({0, 2, 3, 4, 7})) == "0,2-4,7"
    with pytest.raises(argparse.ArgumentTypeError, match="not a list of CPUs"):
        cpu_list("one")
    with pytest.raises(argparse.ArgumentTypeError, match="may run on CPUs"):
        cpu_list(str(max(ALLOWED) + 1))
    with pytest.raises(argparse.ArgumentTypeError, match="from low to high"):
        cpu_list("1-0")
    if len(ALLOWED) > 1:
        with pytest.raises(argparse.ArgumentTypeError, match="give one"):
            one_cpu(cpu_text(ALLOWED))


def test_every_thread_takes_the_cpus_those_up_before_and_those_started_after() -> None:
    cpu = max(ALLOWED)
    script = (
        "import json, os, threading\n"
        "from velkin.scheduling import take_cpus\n"
        "stop = threading.Event()\n"
        "before = threading.Thread(target=stop.wait); before.start()\n"
        f"take_cpus(frozenset({{{cpu}}}))\n"
        "after = threading.Thread(target=stop.wait); after.start()\n"
        "tasks = os.listdir('/proc/self/task')\n"
        "print(json.dumps([sorted(os.sched_getaffinity(int(t))) for t in tasks]))\n"
        "stop.set()\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=True
    )
    affinities = json.loads(result.stdout)
    assert len(affinities) >= 3  # the main thread, one started before, one after
    assert affinities == [[cpu]] * len(affinities)


def test_a_bad_cpu_flag_is_refused_in_one_line_before_anything_starts() -> None:
    result = subprocess.run(
        velkin_command("up", "--loop-cpu", str(max(ALLOWED) + 1)),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 2
    assert "argument --loop-cpu" in result.stderr.splitlines()[-1]
    assert "may run on CPUs" in result.stderr.splitlines()[-1]


@pytest.mark.skipif(len(ALLOWED) < 2, reason="one CPU: nothing to keep the loop to")
def test_up_keeps_the_loops_processes_to_its_cpu_and_the_loop_runs(tmp_path: Path) -> None:
    cpu = max(ALLOWED)
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        clock="lockstep",
        loop_cpu=cpu,
        log_dir=tmp_path / "logs",
    )
    stack, config = start_configured_stack(config)
    with stack, open_session(config.options) as session:
        pids = {child.name: child.process.pid for child in stack.children}
        for name in ("sim", "kinematics", "controller"):  # every thread, Zenoh's too
            assert thread_affinities(pids[name]) == {(cpu,)}, name
        assert thread_affinities(pids["router"]) == {tuple(sorted(ALLOWED))}
        ok, first = ask(session, config.namespace, "sim/status", {})
        assert ok
        deadline = time.monotonic() + 30.0
        while (
            ask(session, config.namespace, "sim/status", {})[1]["periods"] < first["periods"] + 500
        ):
            assert time.monotonic() < deadline, "the loop on one CPU does not step"
            time.sleep(0.01)  # between polls of its counter: the loop's CPU is the test's too


def thread_affinities(pid: int) -> set[tuple[int, ...]]:
    """The CPU sets a process's threads may run on, one entry per different set."""
    found = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(ProcessLookupError):  # a thread that ended meanwhile
            found.add(tuple(sorted(os.sched_getaffinity(int(task.name)))))
    return found


def test_the_command_sets_openblas_threads_before_anything_loads_numpy() -> None:
    """velkin.cli.main sets OPENBLAS_NUM_THREADS before the command's module loads: the velkin
    package and its command line load no numpy (OpenBLAS reads the variable once, at load)."""
    probe = (
        "import sys, velkin.cli; print(sorted({'numpy', 'importlib.metadata'} & set(sys.modules)))"
    )
    loaded = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True
    )
    assert loaded.stdout.strip() == "[]"


def test_the_loops_processes_run_zenoh_on_one_thread_the_others_on_zenohs_pools(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """velkin.cli.LOOP_ZENOH_RUNTIME: the simulator's and the controller's Zenoh pools all handed
    over to app's; the kinematics service and the router keep Zenoh's own, a pool each."""
    monkeypatch.delenv("ZENOH_RUNTIME", raising=False)  # velkin's choice, not the runner's
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}", clock="lockstep", log_dir=tmp_path / "logs"
    )
    stack, config = start_configured_stack(config)
    with stack:
        pids = {child.name: child.process.pid for child in stack.children}
        for name in ("sim", "controller"):
            assert zenoh_pools_of(pids[name]) == {"app"}, name
        for name in ("kinematics", "router"):
            assert {"acc", "net", "rx"} <= zenoh_pools_of(pids[name]), name


def zenoh_pools_of(pid: int) -> set[str]:
    """The Zenoh pools a process's threads belong to, from their names (rx-0, app-1, ...)."""
    names = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            names.add((task / "comm").read_text().strip())
    pools = {"acc", "app", "net", "rx", "tx"}
    return {name.split("-")[0] for name in names} & pools
