"""`velkin teleop` through a pseudo-terminal, as a user at a keyboard: a held arrow key moves the
tool along +y, letting go stops it (the dead-man: each command's own timeout), q quits."""

from __future__ import annotations

import os
import pty
import select
import subprocess
import time

import numpy as np
import zenoh

from velkin.robot.kinematics import default_kinematics
from velkin.schemas import sim
from velkin.stack.launch import velkin_command
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call

UP_ARROW = b"\x1b[A"


def tool_at(session: zenoh.Session, namespace: str) -> tuple[np.ndarray, np.ndarray]:
    """The tool's position and linear velocity now."""
    state = call(session, namespace, sim.LATEST_STATE, sim.LatestStateRequest())
    twist = default_kinematics().forward_velocity(state.position, state.velocity)
    return default_kinematics().forward_position(state.position)[0], np.asarray(twist[:3])


def read_all(fd: int, seconds: float, until: bytes | None = None) -> bytes:
    """What the terminal shows within `seconds` (or until `until` appears)."""
    out, deadline = b"", time.monotonic() + seconds
    while time.monotonic() < deadline and (until is None or until not in out):
        ready, _, _ = select.select([fd], [], [], 0.05)
        if ready:
            try:
                out += os.read(fd, 4096)
            except OSError:
                break
    return out


def test_a_held_key_moves_the_tool_and_letting_go_stops_it(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    ns = lockstep_stack.namespace
    main, terminal = pty.openpty()
    process = subprocess.Popen(
        velkin_command("teleop", "--namespace", ns, "--connect", lockstep_stack.options.connect[0],
                       "--speed", "0.05", "--dead-man-s", "0.2"),
        stdin=terminal, stdout=terminal, stderr=terminal, start_new_session=True,
    )  # fmt: skip
    os.close(terminal)
    try:
        shown = read_all(main, 30.0, until=b"arrows")
        assert b"arrows" in shown, shown
        start, _ = tool_at(stack_session, ns)
        moving = []
        for _ in range(20):  # a key held down: the terminal repeats it
            os.write(main, UP_ARROW)
            time.sleep(0.03)
            moving.append(tool_at(stack_session, ns)[1][1])
        moved, _ = tool_at(stack_session, ns)
        shown = read_all(main, 1.5)  # let go: the last command times out
        _, after = tool_at(stack_session, ns)
        assert moved[1] - start[1] > 0.005, "the tool went +y"
        assert max(moving) > 0.03
        assert np.linalg.norm(after) < 1e-3, "it stopped once the key was let go"
        assert b"tool v = (" in shown
        os.write(main, b"q")
        assert process.wait(timeout=10) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        os.close(main)
