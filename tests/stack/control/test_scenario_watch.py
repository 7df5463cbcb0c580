"""A scenario whose stack fails under it says so and exits non-zero. With the controller SIGKILLed
mid Task 3 under `velkin up` (which starts a new one, that holds the arm), `velkin scenario task3`
exited 0 with `came_to_rest: true` and 107 mm/s RMS: figures of two runs, as if of one."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

from stacks import background_up, cmdline

from velkin.schemas import controller as control
from velkin.stack.launch import velkin_command
from velkin.transport.rpc import NoReply, call
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import wait_for_services


def test_a_controller_killed_mid_task3_fails_the_scenario_in_one_line(tmp_path: Path) -> None:
    with background_up(tmp_path, "--log-dir", str(tmp_path)) as up:
        ns = "rrbot"
        with open_session(ZenohOptions(namespace=ns, connect=(up.endpoint,))) as session:
            wait_for_services(session, ns, ["sim", "kinematics", "controller"], timeout_s=30)
            scenario = subprocess.Popen(
                velkin_command("scenario", "task3", "--json", "--connect", up.endpoint),
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                start_new_session=True,
            )
            try:
                deadline = time.monotonic() + 120
                mode = None
                while mode != "end_effector_velocity":
                    assert time.monotonic() < deadline, "Task 3's command is given"
                    assert scenario.poll() is None, scenario.communicate()
                    try:
                        status = call(session, ns, control.STATUS, control.StatusRequest())
                    except NoReply:
                        continue
                    mode = status.mode
                    time.sleep(0.02)
                (pid,) = [p for p in up.children() if "controller" in cmdline(p)[2:4]]
                os.kill(pid, signal.SIGKILL)
                out, err = scenario.communicate(timeout=300)
            finally:
                if scenario.poll() is None:
                    scenario.kill()
                    scenario.wait(timeout=30)
    said = [line for line in err.splitlines() if line.startswith("velkin scenario")]
    print(f"\n{said}")
    assert scenario.returncode == 1, err[-2000:]
    assert len(said) == 1, err[-2000:]
    assert said[0].startswith("velkin scenario: the stack failed under the run: ")
    # which it notices first is a race: the token gone, or the controller up restarted (1 s on)
    gone = "the controller's liveliness token went away" in said[0]
    assert gone or "a new controller started" in said[0], said[0]
    assert said[0].endswith("; no figures")
    assert "Traceback" not in err
    assert "came_to_rest" not in out, "no figures"
