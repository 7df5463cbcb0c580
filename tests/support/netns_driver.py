"""Runs inside the router's namespace in the multi-host tests and prints one JSON report.

    python tests/support/netns_driver.py task3 --connect tcp/127.0.0.1:7447
    python tests/support/netns_driver.py faults --connect tcp/127.0.0.1:7447 --plan PLAN.json

`task3` runs the original's Task 3 across the hosts. `faults` keeps the tool moving at vy = -0.05
m/s (commands renewed every 0.1 s with timeout_s = 1.0) through the phases of the plan, each a
list of shell commands that change the links, then a duration; it reports what the arm did in
each phase.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from velkin.robot.kinematics import default_kinematics
from velkin.scenarios.collect import Collector
from velkin.scenarios.task3_figures import ScenarioConfig
from velkin.scenarios.task3_scenario import run_task3
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.transport.rpc import NoReply, RemoteError, call
from velkin.transport.session import add_zenoh_arguments, open_session, zenoh_options
from velkin.transport.streams import wait_for_services

K = default_kinematics()
SPEED = 0.05  # toward -y: far from both singularities for the whole run


def renew_commands(session: Any, namespace: str, stop: threading.Event) -> None:
    """The operator: the same command again every 0.1 s, each good for 1 s.

    The commands are reliable queries: over a lossy link TCP retransmits them, at the earliest
    after its 200 ms minimum timeout and then backing off. Good for 0.3 s, they ran out behind
    retransmissions and stopped the tool now and then (RMS 6 mm/s at 10 % loss against 0.02 with
    1 s), which measured the operator's dead-man, not the control loop."""
    command = control.EndEffectorVelocityCommand(vx=0.0, vy=-SPEED, vz=0.0, timeout_s=1.0)
    while not stop.wait(0.1):
        try:
            call(session, namespace, control.END_EFFECTOR_VELOCITY, command, timeout_s=0.2)
        except (NoReply, RemoteError):
            continue  # the link is down: the controller's timeout takes over


def phase_report(
    states: list[sim.JointState],
    efforts: list[sim.EffortCommand | sim.DriveCommand],
    start_q3: float,
) -> dict[str, Any]:
    if not states:
        return {"states": 0}
    q = np.array([s.position for s in states])
    qdot = np.array([s.velocity for s in states])
    velocity = K.forward_velocity(q, qdot)[:, :3]
    speed = np.linalg.norm(velocity, axis=1)
    error = np.linalg.norm(velocity - [0.0, -SPEED, 0.0], axis=1)
    seqs = np.array([s.seq for s in states])
    return {
        "states": len(states),
        "efforts_seen": len(efforts),
        "held_fraction": float(np.mean([s.held for s in states])),
        "max_tool_speed_m_s": float(speed.max()),
        "rms_error_mm_s": float(1e3 * np.sqrt(np.mean(error**2))),
        "final_tool_speed_m_s": float(speed[-1]),
        "max_speed_ratio": float(np.max(np.abs(qdot) / np.array(K.model.velocity_limits))),
        "joint3_max_drop_mm": float(1e3 * (start_q3 - q[:, 2].min())),
        "seq_gaps": int(np.sum(np.diff(seqs) != 1)),
        "around_the_fastest": around(states, efforts, speed),
    }


def around(
    states: list[sim.JointState],
    efforts: list[sim.EffortCommand | sim.DriveCommand],
    speed: np.ndarray,
) -> dict[str, Any]:
    """The evidence, should a phase's speed come out wrong: the states about the fastest one
    (seq, held, tool speed m/s, joint velocities) and the commands the simulator took before it."""
    i = int(np.argmax(speed))
    seq = states[i].seq
    return {
        "states": [
            (s.seq, s.held, round(float(speed[j]), 4), [round(v, 4) for v in s.velocity])
            for j, s in enumerate(states[max(i - 6, 0) : i + 4], start=max(i - 6, 0))
        ],
        "commands_before": [
            {k: v for k, v in msgspec.structs.asdict(e).items() if k != "stamp_ns"}
            for e in [e for e in efforts if e.seq <= seq][-3:]
        ],
    }


def faults(session: Any, namespace: str, plan: list[dict[str, Any]]) -> dict[str, Any]:
    wait_for_services(session, namespace, ["sim", "kinematics", "controller"], timeout_s=60)
    collector = Collector(session, namespace, efforts=True)
    call(session, namespace, control.STOP, control.StopRequest())
    call(
        session,
        namespace,
        sim.RESET,
        sim.ResetRequest(q=[0.0, 1.5707963267948966, 1.0], qdot=[0.0] * 3),
    )
    stop = threading.Event()
    renewer = threading.Thread(target=renew_commands, args=(session, namespace, stop), daemon=True)
    renewer.start()
    time.sleep(1.0)
    collector.collect()
    start_q3 = collector.states[-1].position[2]
    report: dict[str, Any] = {"phases": []}
    for phase in plan:
        collector.collect()
        first_state, first_effort = len(collector.states), len(collector.efforts)
        started_ns = time.time_ns()
        for command in phase.get("actions", []):
            subprocess.run(command, shell=True, check=True, timeout=30)
        time.sleep(phase["seconds"])
        collector.collect()
        states, efforts = collector.states[first_state:], collector.efforts[first_effort:]
        entry = {"name": phase["name"], **phase_report(states, efforts, start_q3)}
        if phase.get("reaction"):  # how long until the simulator held the arm
            last = max((e.stamp_ns for e in collector.efforts[:first_effort]), default=started_ns)
            held = next((s for s in states if s.held), None)
            entry["held_after_last_effort_ms"] = (
                None if held is None else (held.stamp_ns - max(last, 0)) * 1e-6
            )
            entry["held_after_cut_ms"] = (
                None if held is None else (held.stamp_ns - started_ns) * 1e-6
            )
        if phase.get("recovery"):
            moving = next(
                (
                    s
                    for s in states
                    if not s.held
                    and abs(np.linalg.norm(K.forward_velocity(s.position, s.velocity)[:3]) - SPEED)
                    < 0.005
                ),
                None,
            )
            entry["moving_again_after_s"] = (
                None if moving is None else (moving.stamp_ns - started_ns) * 1e-9
            )
        report["phases"].append(entry)
    stop.set()
    renewer.join(timeout=2)
    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("task", choices=("task3", "faults"))
    parser.add_argument("--plan", type=Path)
    add_zenoh_arguments(parser)
    args = parser.parse_args()
    options = zenoh_options(args)
    with open_session(options) as session:
        if args.task == "task3":
            figures = run_task3(session, options.namespace, ScenarioConfig())
            print(json.dumps(asdict(figures)), flush=True)
        else:
            plan = json.loads(args.plan.read_text()) if args.plan else []
            print(json.dumps(faults(session, options.namespace, plan)), flush=True)


if __name__ == "__main__":
    main()
