"""Fixtures that start real processes: a lockstep stack a module's tests share, a demo run,
and a recorded run (every test under tests/stack/ is marked `stack`)."""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh
from stacks import recorder_settled, start_observed_stack, start_up_stack, stop_first

from velkin.recording.mcap_io import topic_for_key
from velkin.schemas import controller, sim
from velkin.stack.launch import velkin_command
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import open_session
from velkin.transport.streams import wait_for_services


@pytest.fixture(scope="module")
def lockstep_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[UpConfig]:
    """One lockstep stack (router, sim, kinematics, controller) shared by a module's tests."""
    stack, config = start_up_stack(tmp_path_factory.mktemp("stack"))
    with stack:
        yield config


@pytest.fixture
def stack_session(lockstep_stack: UpConfig) -> Iterator[zenoh.Session]:
    """A session connected to the module's stack."""
    with open_session(lockstep_stack.options) as session:
        wait_for_services(
            session, lockstep_stack.namespace, ["sim", "kinematics", "controller"], timeout_s=30
        )
        yield session


@pytest.fixture(scope="session")
def demo_run(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """One `velkin demo` run (lockstep, Task 3), as a user starts it: its output folder and what
    the command printed (test_demo checks what it leaves, test_resim re-runs its recording)."""
    out = tmp_path_factory.mktemp("demo") / "run"
    result = subprocess.run(
        velkin_command("demo", "--output-dir", str(out), "--max-run-s", "6"),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env={**os.environ, "CI": "true"},
    )
    return out, result


@pytest.fixture(scope="session")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A lockstep run recorded from its first joint state: commands, then the stack stopped
    before the recorder, so that the file holds everything that was published (the recording's
    and the Foxglove channels' tests read it)."""
    tmp_path = tmp_path_factory.mktemp("recorded")
    path = tmp_path / "run.mcap"
    stack, up = start_observed_stack(tmp_path, record=path)
    with stack, open_session(up.options) as session:
        ns = up.namespace
        call(
            session,
            ns,
            controller.JOINT_VELOCITY,
            controller.JointVelocityCommand(vq1=0.2, vq2=-0.1, vq3=0.0),
        )
        while call(session, ns, sim.STATUS, sim.SimStatusRequest()).sim_time_s < 1.0:
            time.sleep(0.05)
        call(
            session,
            ns,
            controller.END_EFFECTOR_VELOCITY,
            controller.EndEffectorVelocityCommand(vx=0.0, vy=0.05, vz=0.0),
        )
        while call(session, ns, sim.STATUS, sim.SimStatusRequest()).sim_time_s < 2.0:
            time.sleep(0.05)
        codes = stop_first(stack, ["controller", "kinematics"])
        last = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
        codes |= stop_first(stack, ["sim"])
        topic = topic_for_key(sim.JOINT_STATES.key_in(ns))
        status = recorder_settled(session, ns, topic, last.seq)  # the last messages reached it
        codes |= stop_first(stack, ["recorder"])
    return {"path": path, "last_seq": last.seq, "codes": codes, "status": status, "namespace": ns}
