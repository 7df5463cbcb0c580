"""Hosts for the tests: Linux network namespaces joined by veth links, made and removed here.

Three hosts: `router` in the middle, `sim` and `ctl` each on a link of their own to it. Every
address is one this module assigns inside namespaces it creates; nothing touches the machine's
own network. Needs root (or CAP_NET_ADMIN and CAP_SYS_ADMIN), iproute2, and nftables for loss.
"""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import pytest

_serial = itertools.count()


def _ip(*words: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *words], capture_output=True, text=True, check=check, timeout=30)


def require_namespaces() -> None:
    """Skip the test, saying why, where namespaces cannot be made."""
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2): cannot build test hosts from network namespaces")
    probe = f"vkprobe{os.getpid()}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        pytest.skip(f"cannot create network namespaces here ({made.stderr.strip()}): needs root")
    _ip("netns", "del", probe, check=False)


@dataclass(frozen=True)
class Link:
    """One veth link: the router's end and the host's end, with their addresses."""

    host: str  # namespace of the host
    device: str  # the host's end
    router_address: str
    host_address: str


@dataclass(frozen=True)
class Topology:
    """The namespaces and links of one test."""

    router: str
    links: dict[str, Link]  # by host role: "sim", "ctl"

    def run_in(self, namespace: str, command: list[str]) -> list[str]:
        """A command line that runs `command` inside a namespace."""
        return ["ip", "netns", "exec", namespace, *command]


@contextmanager
def three_hosts() -> Iterator[Topology]:
    """router <-> sim (10.77.1.0/24) and router <-> ctl (10.77.2.0/24), in namespaces made here."""
    require_namespaces()
    tag = f"{os.getpid() % 10000}{next(_serial)}"
    router = f"vkr{tag}"
    # The namespaces are private: every topology may use the same addresses.
    links = {
        "sim": Link(f"vks{tag}", f"vks{tag}h", "10.77.1.1", "10.77.1.2"),
        "ctl": Link(f"vkc{tag}", f"vkc{tag}h", "10.77.2.1", "10.77.2.2"),
    }
    made: list[str] = []
    try:
        for namespace in (router, *(link.host for link in links.values())):
            _ip("netns", "add", namespace)
            made.append(namespace)
            _ip("-n", namespace, "link", "set", "lo", "up")
        for link in links.values():
            router_end = f"{link.device[:-1]}r"
            _ip("link", "add", router_end, "type", "veth", "peer", "name", link.device)
            _ip("link", "set", router_end, "netns", router)
            _ip("link", "set", link.device, "netns", link.host)
            _ip("-n", router, "addr", "add", f"{link.router_address}/24", "dev", router_end)
            _ip("-n", link.host, "addr", "add", f"{link.host_address}/24", "dev", link.device)
            _ip("-n", router, "link", "set", router_end, "up")
            _ip("-n", link.host, "link", "set", link.device, "up")
        yield Topology(router, links)
    finally:
        for namespace in made:  # removing a namespace removes its veth ends too
            _ip("netns", "del", namespace, check=False)
