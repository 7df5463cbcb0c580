"""The one helper for Zenoh flags: safe defaults, and flags that override them."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import pytest
import zenoh

from velkin.transport.session import (
    ZenohOptions,
    add_zenoh_arguments,
    check_namespace,
    zenoh_options,
)
from velkin.transport.streams import declare_stream_publisher, wait_for_subscribers


def parse(*flags: str) -> ZenohOptions:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser)
    return zenoh_options(parser.parse_args(list(flags)))


def value(options: ZenohOptions, path: str) -> object:
    return json.loads(options.config().get_json(path))


def test_defaults_stay_on_loopback_with_multicast_off() -> None:
    options = parse()
    assert options.namespace == "rrbot"
    assert value(options, "mode") == "peer"
    assert value(options, "scouting/multicast/enabled") is False
    assert value(options, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert value(options, "connect/endpoints") == ["tcp/127.0.0.1:7447"]


def test_a_router_listens_on_the_well_known_loopback_port() -> None:
    options = parse("--mode", "router")
    assert value(options, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert value(options, "connect/endpoints") == []


def test_flags_override_and_repeat() -> None:
    options = parse(
        "--namespace",
        "lab/arm1",
        "--mode",
        "client",
        "--connect",
        "tcp/127.0.0.1:1",
        "--connect",
        "tcp/127.0.0.1:2",
    )
    assert options.namespace == "lab/arm1"
    assert value(options, "mode") == "client"
    assert value(options, "connect/endpoints") == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]
    assert parse(*options.to_flags()) == options


def test_a_config_file_is_the_base_and_flags_still_win(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9"] }, /* a comment */ }'
    )
    assert value(parse("--config", str(path)), "mode") == "client"
    assert value(
        parse("--config", str(path), "--connect", "tcp/127.0.0.1:8"), "connect/endpoints"
    ) == ["tcp/127.0.0.1:8"]
    with pytest.raises(FileNotFoundError):
        parse("--config", str(tmp_path / "missing.json5")).config()


@pytest.mark.parametrize("namespace", ["", "a/*", "a/**", "a//b", "a$b", "/a", "a?"])
def test_namespaces_with_wildcards_or_empty_chunks_are_refused(namespace: str) -> None:
    with pytest.raises(ValueError, match="namespace"):
        check_namespace(namespace)


def test_a_stream_waits_until_its_subscriber_is_known_and_no_longer(
    session_pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    server, client = session_pair
    publisher = declare_stream_publisher(server, "waiting/states")
    started = time.monotonic()
    assert wait_for_subscribers([publisher], 0.3) == 0, "nobody subscribes yet"
    assert time.monotonic() - started >= 0.3
    got: list[bytes] = []
    client.declare_subscriber("waiting/**", lambda sample: got.append(sample.payload.to_bytes()))
    assert wait_for_subscribers([publisher], 10.0) == 1
    publisher.put(b"first")  # sent at once: the session now routes it to the subscriber
    deadline = time.monotonic() + 5.0
    while not got and time.monotonic() < deadline:
        time.sleep(0.01)
    assert got == [b"first"]
