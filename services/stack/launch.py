"""Starting and stopping velkin processes: each a real subprocess, stopped by its own process id.

Children are started with `subprocess` (never forked from a process that holds a Zenoh session),
in sessions of their own so that a Ctrl-C in the terminal reaches them only through the launcher,
and stopped with SIGINT, then SIGTERM, then SIGKILL, each after a grace period.
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO

import zenoh

from velkin.process import PARENT_PID_ENV, RUN_ID_ENV, STACKS_SIGNAL, Closable, StartupError
from velkin.transport.session import ZenohOptions
from velkin.transport.streams import wait_for_services

log = logging.getLogger("velkin.launch")


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def connect_endpoint_for(listen: str) -> str:
    """Where a local process connects to reach a router listening on `listen`."""
    protocol, _, address = listen.partition("/")
    host, _, port = address.rpartition(":")
    if not port.isdigit() or port == "0":
        raise ValueError(f"the router must listen on a fixed port, not {listen!r}")
    if host in ("0.0.0.0", "[::]", ""):
        host = "127.0.0.1"
    return f"{protocol}/{host}:{port}"


def check_free(listen: str) -> None:
    """Raise StartupError if something already listens on a router's endpoint (a second `velkin
    up` on a taken port printed a router traceback, started its services anyway and reported
    the first stack's tokens as its own)."""
    protocol, _, address = listen.partition("/")
    host, _, port = address.split("?")[0].split("#")[0].rpartition(":")
    kinds = {"tcp": socket.SOCK_STREAM, "udp": socket.SOCK_DGRAM}
    if protocol not in kinds or not port.isdigit() or port == "0":
        return  # another protocol, or a free port: Zenoh says what goes wrong
    host = host.strip("[]") or "0.0.0.0"
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, kinds[protocol]) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, int(port)))
        except OSError as error:
            raise StartupError(
                f"{listen} is taken ({error.strerror}): another router or stack listens there; "
                "stop it, or choose another port (--listen "
                f"{protocol}/{host}:{int(port) + 1})"
            ) from None


def velkin_command(subcommand: str, *arguments: str) -> list[str]:
    """The command line that runs `velkin SUBCOMMAND ...` with this interpreter."""
    return [sys.executable, "-m", "velkin.cli", subcommand, *arguments]


@dataclass
class Child:
    """One started process."""

    name: str
    process: subprocess.Popen[bytes]
    log_path: Path | None = None
    log_file: IO[bytes] | None = field(default=None, repr=False)
    command: list[str] = field(default_factory=list)  # what started it, to start it again
    started_at: float = field(default_factory=time.monotonic)

    def running(self) -> bool:
        return self.process.poll() is None


class StackFailedToStart(StartupError, RuntimeError):
    """A process of the stack exited or never got ready: the text names which, and how (the CLI
    prints it in one line, exit status 2)."""


#: How much of a log's end is read for its last line.
LOG_TAIL_BYTES = 4096


def last_line(path: Path) -> str | None:
    """The last non-empty line of a log (its end only: a log may be large), None if none."""
    try:
        with path.open("rb") as stream:
            stream.seek(max(0, path.stat().st_size - LOG_TAIL_BYTES))
            lines = stream.read().decode("utf-8", "replace").splitlines()
    except OSError:
        return None
    said = [line.strip() for line in lines if line.strip()]
    return said[-1] if said else None


def stop_process(process: subprocess.Popen[bytes], *, grace_s: float = 5.0) -> int:
    """Stop one process we started: SIGINT, then SIGTERM, then SIGKILL. Its exit code. One still
    running after SIGINT's grace is first asked for its threads' stacks (STACKS_SIGNAL, into its
    log), so that a hang says where it hung."""
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if process.poll() is not None:
            break
        with contextlib.suppress(ProcessLookupError):
            if signum == signal.SIGTERM and catches(process.pid, STACKS_SIGNAL):
                process.send_signal(STACKS_SIGNAL)
                time.sleep(0.1)  # for faulthandler's write, before SIGTERM may end the process
            process.send_signal(signum)
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(timeout=grace_s)
    return process.wait()


def catches(pid: int, signum: int) -> bool:
    """Whether process `pid` has a handler for `signum` (its SigCgt mask in /proc): a process
    that is not velkin's would die of STACKS_SIGNAL, not write its stacks."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = next(
        (line.split()[1] for line in status.splitlines() if line.startswith("SigCgt")), "0"
    )
    return bool(int(caught, 16) >> (signum - 1) & 1)


class Stack(Closable):
    """velkin processes started together and stopped together, last started first stopped."""

    def __init__(self, options: ZenohOptions, *, log_dir: Path | None = None) -> None:
        self.options = options
        self.log_dir = log_dir
        self.children: list[Child] = []
        #: In each child's environment and so in its services' liveliness tokens: this stack's
        #: "ready" is its own processes', not another stack's under the same namespace.
        self.run_id = secrets.token_hex(4)
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)

    def start(self, name: str, subcommand: str, *arguments: str, zenoh_flags: bool = True) -> Child:
        """Start `velkin SUBCOMMAND ARGUMENTS` with this stack's Zenoh flags."""
        flags = self.options.to_flags() if zenoh_flags else []
        return self.start_command(name, velkin_command(subcommand, *arguments, *flags))

    def start_command(self, name: str, command: list[str]) -> Child:
        """Start any command as one of this stack's processes, its output in NAME.log."""
        log_path = None if self.log_dir is None else self.log_dir / f"{name}.log"
        log_file = None if log_path is None else log_path.open("ab")
        process = subprocess.Popen(
            command,
            stdin=subprocess.DEVNULL,
            stdout=log_file,
            stderr=log_file,
            start_new_session=True,
            env={  # it dies with this process, and names this stack in its tokens
                **os.environ,
                PARENT_PID_ENV: str(os.getpid()),
                RUN_ID_ENV: self.run_id,
            },
        )
        child = Child(name, process, log_path, log_file, list(command))
        self.children.append(child)
        log.info("started %s (pid %d)", name, process.pid)
        return child

    def restart(self, child: Child, command: list[str] | None = None) -> Child:
        """Start an exited child again, with its command or `command`, in its place (so that
        the stack still stops last started first), its log appended to."""
        if child.log_file is not None:
            child.log_file.close()
        place = self.children.index(child)
        again = self.start_command(child.name, command or child.command)
        self.children.pop()
        self.children[place] = again
        return again

    def forget(self, child: Child) -> None:
        """Leave an exited child out of the stack (it is not started again)."""
        if child.log_file is not None:
            child.log_file.close()
        self.children.remove(child)

    def start_router(self, listen: str, *arguments: str) -> Child:
        """Start `velkin router` on `listen` and wait until it accepts this stack's processes."""
        check_free(listen)
        child = self.start("router", "router", "--listen", listen, *arguments, zenoh_flags=False)
        wait_for_router(connect_endpoint_for(listen), child=child, options=self.options)
        return child

    def wait_ready(
        self, session: zenoh.Session, services: list[str], *, timeout_s: float = 30.0
    ) -> None:
        """Block until each service's liveliness token is up, or raise StackFailedToStart
        naming what failed: at once when one of the stack's processes exits (a URDF that does
        not load: each service's one line, then the stack stops), else after timeout_s."""
        try:
            wait_for_services(
                session,
                self.options.namespace,
                services,
                timeout_s=timeout_s,
                run=self.run_id,
                failed=lambda: self.first_exit(("router", *services)),
            )
        except TimeoutError as error:
            raise StackFailedToStart(f"{error}; {self.describe_failures()}") from None

    def first_exit(self, names: tuple[str, ...]) -> str | None:
        """The first of the named children that has exited, with its exit code and its log's
        last line (an observer that exits once it was ready is the supervisor's to restart)."""
        for child in self.children:
            if child.name in names and not child.running():
                said = last_line(child.log_path) if child.log_path else None
                return f"{child.name} exited with {child.process.returncode}" + (
                    f" ({said})" if said else ""
                )
        return None

    def describe_failures(self) -> str:
        """Which children have exited, and where their logs are."""
        dead = [
            f"{c.name} exited with {c.process.returncode}"
            + (f" (log: {c.log_path})" if c.log_path else "")
            for c in self.children
            if not c.running()
        ]
        return "; ".join(dead) or "every process is still running"

    def stop(self, *, grace_s: float = 5.0, keep: tuple[str, ...] = ()) -> dict[str, int]:
        """Stop every child but those named in `keep`, last started first; their exit codes by
        name."""
        codes = {}
        for child in reversed(list(self.children)):
            if child.name in keep:
                continue
            codes[child.name] = stop_process(child.process, grace_s=grace_s)
            if child.log_file is not None:
                child.log_file.close()
            self.children.remove(child)
        return codes

    def close(self) -> None:
        self.stop()


def wait_for_router(
    endpoint: str,
    *,
    child: Child | None = None,
    timeout_s: float = 20.0,
    options: ZenohOptions | None = None,
) -> None:
    """Block until a Zenoh client (with the credentials of `options`, if any) can connect."""
    config = replace(
        options or ZenohOptions(), mode="client", connect=(endpoint,), listen=()
    ).config()
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with zenoh.open(config):
                return
        except zenoh.ZError:
            if child is not None and not child.running():
                raise RuntimeError(
                    f"the router exited with {child.process.returncode}"
                    + (f" (log: {child.log_path})" if child.log_path else "")
                ) from None
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"no router answered at {endpoint} within {timeout_s} s"
                ) from None
            time.sleep(0.1)
