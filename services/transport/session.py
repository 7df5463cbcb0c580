"""The one place that turns velkin's Zenoh flags into a `zenoh.Config` and opens the session.

The default scheme, with no flags: a router listens on tcp/127.0.0.1:7447 (`velkin router`, or the
one `velkin up` starts); every other process is a peer that connects to it and listens on a free
loopback port of its own, so that peers then talk to each other directly. Multicast scouting is
off, and nothing listens beyond 127.0.0.1.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, cast, get_args

import zenoh

from velkin.process import StartupError
from velkin.schemas.base import DEFAULT_NAMESPACE, MAX_MESSAGE_BYTES

log = logging.getLogger("velkin.transport")

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
LOOPBACK_FREE_PORT = "tcp/127.0.0.1:0"
START_A_ROUTER = "start `velkin router` or `velkin up`"
TX_QUEUE_BATCHES = 16
#: How long (us) a dropping put waits for room in a full transmit queue before it drops (Zenoh's
#: default 1 ms): the control loop's puts must not wait for a stalled observer's link.
DROP_WAIT_US = 50
TX_QUEUE = "transport/link/tx/queue"
OBSERVER_LEASE_S = 60.0
ZenohMode = Literal["peer", "client", "router"]
MODES: tuple[ZenohMode, ...] = get_args(ZenohMode)
ArgumentContainer = argparse.ArgumentParser | argparse._ArgumentGroup


def check_namespace(namespace: str) -> str:
    """The namespace if it is a plain key expression (no wildcards, no empty chunks)."""
    if not namespace or any(c in namespace for c in "*$#?") or "" in namespace.split("/"):
        raise ValueError(
            f"namespace {namespace!r} must be a key expression without wildcards or empty chunks"
        )
    zenoh.KeyExpr(namespace)
    return namespace


@dataclass(frozen=True)
class ZenohOptions:
    """How a process joins the Zenoh network, and under which namespace its keys live."""

    namespace: str = DEFAULT_NAMESPACE
    #: False where neither --namespace nor $VELKIN_NAMESPACE said it: a process that runs an arm
    #: then takes the robot's name (transport.namespaces).
    namespace_given: bool = True
    mode: ZenohMode | None = None  # None: the config file's mode, else peer
    #: The lease this session announces (None: Zenoh's 10 s): how long the others keep their
    #: links to it while it is silent. Observers announce OBSERVER_LEASE_S: a recorder frozen
    #: past 10 s lost its direct links to the other peers and, seen here, never got the
    #: simulator's joint states again; within its lease every stream comes back.
    lease_s: float | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    user: str | None = None  # user/password authentication on the transport...
    password_file: Path | None = None  # ...the password read from a file, never a flag
    credentials_file: Path | None = None  # a router's `user:password` lines it accepts
    access_control_file: Path | None = None  # a router's access_control rules (JSON5)

    def resolved_mode(self) -> ZenohMode:
        if self.mode is not None:
            return self.mode
        if self.config_file is not None:
            mode = json.loads(_file_config(self.config_file).get_json("mode") or '"peer"')
            return cast(ZenohMode, mode or "peer")
        return "peer"

    def reaches(self) -> str:
        """Where this session connects, as a user reads it (the flags', else its mode's default)."""
        return ", ".join(self.connect or default_connect(self.resolved_mode()))

    def config(self) -> zenoh.Config:
        """The zenoh.Config these options describe."""
        mode = self.resolved_mode()
        if self.config_file is not None:
            config = _file_config(self.config_file)
        else:
            config = zenoh.Config()
            config.insert_json5("scouting/multicast/enabled", "false")
            config.insert_json5("listen/endpoints", json.dumps(default_listen(mode)))
            config.insert_json5("connect/endpoints", json.dumps(default_connect(mode)))
        config.insert_json5("mode", json.dumps(mode))
        if self.listen:
            config.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        if self.connect:
            config.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        self._secure(config)
        _limit_message_size(config)
        _allow_a_udp_link_beside(config, mode)
        # Zenoh's largest transmit queue (16 batches, of 2 by default) at velkin's priority: the
        # streams are express and drop on a full queue; with 2, a recorder client of the router
        # lost runs of joint states in most runs of tests/stack/recording/test_recording.py.
        config.insert_json5(f"{TX_QUEUE}/size/data", str(TX_QUEUE_BATCHES))
        drop_wait = f"{TX_QUEUE}/congestion_control/drop/wait_before_drop"
        config.insert_json5(drop_wait, str(DROP_WAIT_US))  # then a put to a full queue drops
        if self.lease_s is not None:
            config.insert_json5("transport/link/tx/lease", str(round(self.lease_s * 1000)))
        return config

    def _secure(self, config: zenoh.Config) -> None:
        if (self.user is None) != (self.password_file is None):
            raise ValueError("--user and --password-file go together")
        if self.user is not None and self.password_file is not None:
            password = _read(self.password_file, "password file").strip()
            config.insert_json5("transport/auth/usrpwd/user", json.dumps(self.user))
            config.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
        if self.credentials_file is not None:
            _read(self.credentials_file, "credentials file")
            config.insert_json5(
                "transport/auth/usrpwd/dictionary_file", json.dumps(str(self.credentials_file))
            )
        if self.access_control_file is not None:
            config.insert_json5(
                "access_control", _read(self.access_control_file, "access control file")
            )

    def to_flags(self) -> list[str]:
        """The command-line flags that give another process these options (the router's own
        credentials and access control stay with the router)."""
        flags = ["--namespace", self.namespace]
        if self.mode is not None:
            flags += ["--mode", self.mode]
        for endpoint in self.connect:
            flags += ["--connect", endpoint]
        for endpoint in self.listen:
            flags += ["--listen", endpoint]
        if self.config_file is not None:
            flags += ["--config", str(self.config_file)]
        if self.user is not None and self.password_file is not None:
            flags += ["--user", self.user, "--password-file", str(self.password_file)]
        return flags


def _limit_message_size(config: zenoh.Config) -> None:
    """The transport's message-size limit: velkin's, unless a config file sets a smaller one."""
    key = "transport/link/rx/max_message_size"
    configured = json.loads(config.get_json(key) or "null")
    if not isinstance(configured, int) or configured > MAX_MESSAGE_BYTES:
        config.insert_json5(key, str(MAX_MESSAGE_BYTES))


def _endpoints(config: zenoh.Config, key: str) -> list[str]:
    value = json.loads(config.get_json(key) or "[]")
    return [str(e) for e in value] if isinstance(value, list) else []


def _allow_a_udp_link_beside(config: zenoh.Config, mode: ZenohMode) -> None:
    """Two links to a peer where the endpoints mix UDP with TCP (or another reliable protocol),
    e.g. `--connect tcp/R:7447 --connect udp/R:7447`: Zenoh then sends the best-effort streams over
    the UDP link, where a lost datagram costs one sample, and the reliable commands and queries
    over the TCP one. With Zenoh's default of one link, all of it takes the first endpoint."""
    endpoints = _endpoints(config, "listen/endpoints") + _endpoints(config, "connect/endpoints")
    protocols = {endpoint.split("/", 1)[0] for endpoint in endpoints}
    if "udp" not in protocols or len(protocols) < 2:
        return
    if json.loads(config.get_json("transport/unicast/max_links") or "1") == 1:
        config.insert_json5("transport/unicast/max_links", "2")
    if mode == "client":
        log.warning(
            "a client opens one link only (eclipse-zenoh/zenoh#2142): run as a peer for the "
            "streams to take UDP beside TCP"
        )


def _read(path: Path, what: str) -> str:
    if not path.is_file():
        raise FileNotFoundError(f"{what} {path} does not exist")
    return path.read_text(encoding="utf-8")


def _file_config(path: Path) -> zenoh.Config:
    if not path.is_file():
        raise FileNotFoundError(f"Zenoh config file {path} does not exist")
    return zenoh.Config.from_file(str(path))


def default_listen(mode: ZenohMode) -> list[str]:
    """Routers listen on the well-known loopback port; peers on a free loopback port."""
    return {"router": [DEFAULT_ROUTER_ENDPOINT], "peer": [LOOPBACK_FREE_PORT], "client": []}[mode]


def default_connect(mode: ZenohMode) -> list[str]:
    """Peers and clients connect to the router on loopback."""
    return [] if mode == "router" else [DEFAULT_ROUTER_ENDPOINT]


def add_zenoh_arguments(parser: argparse.ArgumentParser, *, observer: bool = False) -> None:
    """The flags every velkin process shares; an observer (recorder, viewer) announces a long
    lease, so that a frozen observer keeps its links (see ZenohOptions.lease_s)."""
    group = parser.add_argument_group(
        "Zenoh",
        "With none of these, the process joins the router at "
        f"{DEFAULT_ROUTER_ENDPOINT} as a peer, listening on loopback only, multicast off.",
    )
    add_namespace_argument(group)
    parser.set_defaults(lease_s=OBSERVER_LEASE_S if observer else None)
    group.add_argument("--mode", choices=MODES, help="Zenoh mode (default: peer, or the config's)")
    group.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable (default: {DEFAULT_ROUTER_ENDPOINT})",
    )
    group.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (default: {LOOPBACK_FREE_PORT} for a peer)",
    )
    group.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="a Zenoh JSON5 config file; the flags above override its values",
    )
    add_user_arguments(group)


def add_namespace_argument(parser: ArgumentContainer) -> None:
    """--namespace, from $VELKIN_NAMESPACE when it is set; else left to the command (None)."""
    parser.add_argument(
        "--namespace",
        default=os.environ.get("VELKIN_NAMESPACE"),
        help="prefix of every key (default: $VELKIN_NAMESPACE; else a process that runs an arm "
        "takes the robot's name, e.g. panda, and a client the namespace of the one stack it "
        f"finds; {DEFAULT_NAMESPACE} where it finds none or several)",
    )


def add_user_arguments(parser: ArgumentContainer) -> None:
    """--user and --password-file: user/password authentication on the transport."""
    parser.add_argument(
        "--user",
        metavar="NAME",
        help="authenticate to the router as NAME (user/password on the transport)",
    )
    parser.add_argument(
        "--password-file", type=Path, metavar="FILE", help="the password for --user, read from FILE"
    )


def add_router_security_arguments(parser: ArgumentContainer) -> None:
    """A router's --credentials and --access-control."""
    parser.add_argument(
        "--credentials",
        type=Path,
        metavar="FILE",
        help="require user/password authentication: FILE holds the accepted `user:password` lines",
    )
    parser.add_argument(
        "--access-control",
        type=Path,
        metavar="FILE",
        help="Zenoh access control rules (the JSON5 `access_control` object), e.g. "
        "docker/zenoh/access-control.json5; the other processes then run as clients",
    )


def zenoh_options(args: argparse.Namespace) -> ZenohOptions:
    """ZenohOptions from the shared flags (the namespace checked)."""
    return ZenohOptions(
        namespace=check_namespace(args.namespace or DEFAULT_NAMESPACE),
        namespace_given=args.namespace is not None,
        mode=args.mode,
        lease_s=getattr(args, "lease_s", None),
        connect=tuple(args.connect),
        listen=tuple(args.listen),
        config_file=args.config,
        user=args.user,
        password_file=args.password_file,
    )


def open_session(options: ZenohOptions) -> zenoh.Session:
    """Open the process's one Zenoh session; use it in a `with` block. A client that reaches
    no router cannot open one: StartupError says so in one line (it was a 14-line traceback)."""
    try:
        return zenoh.open(options.config())
    except zenoh.ZError as error:
        mode = options.resolved_mode()
        reason = (
            f"nothing listens at {options.reaches()}: {START_A_ROUTER}"
            if mode == "client"
            else str(error)
        )
        raise StartupError(f"cannot open a Zenoh session as a {mode}: {reason}") from None
