"""The Foxglove server behind the shipped access control rules: `velkin up --foxglove` runs it as
its own Zenoh user (`foxglove`), which receives every stream and asks only the queryables that
read; a WebSocket client without credentials gets what that user may, and no command."""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import replace

import pytest
from credentials import ACL, credential, secured_stack
from foxglove_client import SUBPROTOCOLS, FoxgloveClient
from stacks import run_velkin, start_configured_stack
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from velkin.schemas import ENDPOINTS, sim
from velkin.schemas import controller as control
from velkin.stack.launch import free_loopback_port
from velkin.stack.up import UpConfig
from velkin.transport.rpc import NoReply, call
from velkin.transport.session import open_session

USERS = ("velkin", "operator", "observer", "foxglove")
EVIL = "http://evil.example.com"


def acl_rule_keys(rule_id: str) -> set[str]:
    """The key expressions of one rule in the shipped rules (JSON5, read as its text)."""
    text = ACL.read_text()
    rule = text[text.index(f'id: "{rule_id}"') :]
    keys = rule[rule.index("key_exprs:") :]
    keys = keys[: keys.index("]")]
    return set(re.findall(r'"([^"]+)"', keys))


def test_the_rules_foxglove_asks_under_are_velkins_read_only_endpoints() -> None:
    read_only = {f"rrbot/{e.key}" for e in ENDPOINTS if not e.actuates}
    assert acl_rule_keys("ask what only reads") == read_only


@pytest.fixture(scope="module")
def secured_foxglove(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[UpConfig, str]]:
    """`velkin up --foxglove --foxglove-user foxglove ...` behind credentials and the shipped
    rules; the stack's config and the Foxglove server's URL."""
    tmp = tmp_path_factory.mktemp("acl")
    secured, passwords = secured_stack(tmp, USERS)
    port = free_loopback_port()
    config = replace(
        secured,
        foxglove_port=port,
        foxglove_password_file=credential(tmp, "foxglove", passwords),
    )
    stack, _ = start_configured_stack(config)
    with stack:
        yield config, f"ws://127.0.0.1:{port}"


@pytest.mark.slow
def test_foxglove_reads_the_stack_as_its_own_user_and_commands_nothing(
    secured_foxglove: tuple[UpConfig, str],
) -> None:
    config, url = secured_foxglove
    topic = "/" + sim.JOINT_STATES.key_in(config.namespace)
    protocols = [Subprotocol(s) for s in SUBPROTOCOLS]
    with connect(url, subprotocols=protocols, close_timeout=1) as ws:
        client = FoxgloveClient(ws)
        client.wait_for([topic, "/tf"], ["sim/status", "sim/robot"], timeout_s=10)
        assert not {e.key for e in ENDPOINTS if e.actuates} & set(client.services)
        ok, status = client.call("sim/status", b"{}")
        assert ok, status
        assert status["clock"] == "lockstep", "a read-only query passes the rules"
        states = client.subscribe(topic)
        description = client.subscribe("/robot_description")
        client.pump(1.0)
        assert len(client.received.data.get(states, [])) > 10, "the streams pass the rules"
        assert client.received.data.get(description), "sim/robot passes the rules"
    foxglove = config.options_of("foxglove")
    assert foxglove.user == "foxglove"
    with open_session(foxglove) as session:  # the server's own user, at the Zenoh level
        assert call(session, config.namespace, sim.STATUS, sim.SimStatusRequest()).period_s > 0
        command = control.JointVelocityCommand(vq1=1.0, vq2=0.0, vq3=0.0)
        with pytest.raises(NoReply):
            call(session, config.namespace, control.JOINT_VELOCITY, command, timeout_s=1.0)
        with pytest.raises(NoReply):
            call(session, config.namespace, sim.RESET, sim.ResetRequest(q=[1.0] * 3), timeout_s=1)
    with open_session(config.options) as session:
        assert call(session, config.namespace, control.STATUS, control.StatusRequest()).mode == (
            "stop"
        ), "nothing moved the arm"


def test_up_passes_foxglove_control_through() -> None:
    config = UpConfig(foxglove_port=9000, foxglove_control=True)
    assert config.observers == [("foxglove", ["foxglove", "--port", "9000", "--foxglove-control"])]


def test_up_refuses_foxglove_under_access_control_without_its_own_user() -> None:
    result = run_velkin(
        "up",
        "--listen",
        f"tcp/127.0.0.1:{free_loopback_port()}",
        "--access-control",
        str(ACL),
        "--foxglove",
        timeout_s=30,
    )
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "velkin up: --foxglove under --access-control needs --foxglove-password-file "
        "(the password of --foxglove-user, default foxglove)"
    ]
