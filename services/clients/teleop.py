"""`velkin teleop`: drive the tool from the keyboard, in a plain terminal (over ssh too).

    arrow keys   +y/-y (up, down) and +x/-x (right, left), in the world frame
    w / s        +z / -z
    space        stop
    + / -        speed up / down (x1.5 each, from --speed)
    q            quit (the arm is stopped first)

Each key sends an end-effector velocity command with timeout_s (--dead-man-s, 0.3 s), and a
held key repeats it; so letting go stops the arm within that time: a dead-man, as the command's
own timeout, whatever happens to this process or its terminal. One status line shows the tool's
measured velocity and position (NS/controller/tool) and the speed setting.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import sys
import termios
import tty
from collections.abc import Iterator

import zenoh

from velkin.process import setup_logging
from velkin.schemas import controller as control
from velkin.schemas.base import decode
from velkin.schemas.tool import TOOL, ToolState
from velkin.transport.namespaces import follow_the_stack
from velkin.transport.rpc import RemoteError, call
from velkin.transport.session import add_zenoh_arguments, open_session, zenoh_options
from velkin.transport.streams import NO_STACK_AFTER_S, wait_for_services

#: key (as the terminal sends it) -> the tool direction it moves along, world frame
KEYS: dict[bytes, tuple[float, float, float]] = {
    b"\x1b[A": (0.0, 1.0, 0.0),  # up arrow
    b"\x1b[B": (0.0, -1.0, 0.0),  # down
    b"\x1b[C": (1.0, 0.0, 0.0),  # right
    b"\x1b[D": (-1.0, 0.0, 0.0),  # left
    b"w": (0.0, 0.0, 1.0),
    b"s": (0.0, 0.0, -1.0),
}
STOP, QUIT, FASTER, SLOWER = b" ", b"q", b"+", b"-"
HELP = "arrows: x, y   w/s: z   space: stop   +/-: speed   q: quit"
SPEED_STEP = 1.5
POLL_S = 0.05


@contextlib.contextmanager
def raw_terminal(fd: int) -> Iterator[None]:
    """Keys as they are typed, not echoed, the terminal put back as it was afterwards."""
    if not os.isatty(fd):
        yield
        return
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        yield
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def keys_of(data: bytes) -> list[bytes]:
    """The keys in what the terminal sent: escape sequences whole, other bytes one by one."""
    keys, i = [], 0
    while i < len(data):
        if data[i : i + 2] == b"\x1b[" and i + 2 < len(data):
            keys.append(data[i : i + 3])
            i += 3
        else:
            keys.append(data[i : i + 1])
            i += 1
    return keys


class Teleop:
    """The keys' commands, and the status line."""

    def __init__(self, session: zenoh.Session, namespace: str, speed: float, dead_man_s: float):
        self.session, self.namespace = session, namespace
        self.speed, self.dead_man_s = speed, dead_man_s
        self.tool: ToolState | None = None
        self.last = "ready"
        self._subscriber = session.declare_subscriber(TOOL.key_in(namespace), self._on_tool)

    def _on_tool(self, sample: zenoh.Sample) -> None:
        with contextlib.suppress(Exception):  # a stranger's bytes: the line keeps the last
            self.tool = decode(sample.payload.to_bytes(), ToolState)

    def key(self, key: bytes) -> bool:
        """Act on one key; False to quit."""
        if key == QUIT:
            self.stop()
            return False
        if key == STOP:
            self.stop()
        elif key in (FASTER, SLOWER):
            self.speed *= SPEED_STEP if key == FASTER else 1 / SPEED_STEP
        elif key in KEYS:
            vx, vy, vz = (self.speed * a for a in KEYS[key])
            command = control.EndEffectorVelocityCommand(
                vx=vx, vy=vy, vz=vz, timeout_s=self.dead_man_s
            )
            try:
                call(self.session, self.namespace, control.END_EFFECTOR_VELOCITY, command)
                self.last = f"v = ({vx:g}, {vy:g}, {vz:g})"
            except RemoteError as error:
                self.last = f"refused: {error}"
        return True

    def stop(self) -> None:
        call(self.session, self.namespace, control.STOP, control.StopRequest())
        self.last = "stop"

    def status(self) -> str:
        tool = self.tool
        if tool is None:
            return f"speed {self.speed:.3f} m/s | {self.last} | no tool state yet"
        v, p = tool.twist[:3], tool.position
        return (
            f"speed {self.speed:.3f} m/s | {self.last} | tool v = ({v[0]:+.3f}, {v[1]:+.3f}, "
            f"{v[2]:+.3f}) m/s at ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m"
        )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--speed", type=float, default=0.05, help="tool speed, m/s (default: %(default)s)"
    )
    parser.add_argument(
        "--dead-man-s",
        type=float,
        default=0.3,
        help="each command's timeout_s: the arm stops this long after the last key (default: "
        "%(default)s)",
    )
    add_zenoh_arguments(parser)


def main(args: argparse.Namespace) -> int:
    setup_logging("teleop")
    options = zenoh_options(args)
    fd = sys.stdin.fileno()
    with open_session(options) as session:
        options = follow_the_stack(session, options)
        try:
            wait_for_services(
                session,
                options.namespace,
                ["controller"],
                timeout_s=30.0,
                no_stack_after_s=NO_STACK_AFTER_S,
            )
        except TimeoutError as error:  # a stack without a controller: one line, as velkin call
            print(f"velkin teleop: {error}", file=sys.stderr)
            return 3
        teleop = Teleop(session, options.namespace, args.speed, args.dead_man_s)
        print(HELP, flush=True)
        with raw_terminal(fd):
            running = True
            while running:
                ready, _, _ = select.select([fd], [], [], POLL_S)
                data = os.read(fd, 64) if ready else b""
                if ready and not data:  # the terminal is gone: stop the arm, leave
                    teleop.stop()
                    break
                for key in keys_of(data):
                    running = running and teleop.key(key)
                sys.stdout.write("\r\x1b[K" + teleop.status())
                sys.stdout.flush()
        print()
    return 0
