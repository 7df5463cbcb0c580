"""Access control with Zenoh's own mechanisms: user/password authentication on the transport and
the router's access control rules (docker/zenoh/access-control.json5, the file velkin ships).

Without credentials nothing connects; an observer reads joint states but can neither command
the controller nor reset the simulator; an operator can. Neither declares a liveliness token.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest
import zenoh
from credentials import credential, secured_stack

from velkin.schemas import controller as control
from velkin.schemas import kinematics, sim
from velkin.schemas.base import alive_key, decode
from velkin.stack.launch import Stack, free_loopback_port, wait_for_router
from velkin.stack.up import start_stack
from velkin.transport.rpc import NoReply, call
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import alive_tokens, session_id, wait_for_services


@pytest.fixture(scope="module")
def secured(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, ZenohOptions]]:
    """A stack behind a router with credentials and the shipped rules; options for each user."""
    tmp = tmp_path_factory.mktemp("acl")
    up, passwords = secured_stack(tmp, ("velkin", "operator", "observer"))

    def as_user(user: str | None) -> ZenohOptions:
        file = None if user is None else credential(tmp, user, passwords)
        return replace(up.options, user=user, password_file=file)

    with Stack(up.options, log_dir=up.log_dir) as stack:
        start_stack(
            up, stack
        )  # what `velkin up --user velkin --credentials ... --access-control` does
        yield {
            "velkin": as_user("velkin"),
            "operator": as_user("operator"),
            "observer": as_user("observer"),
            "anonymous": as_user(None),
        }


def test_without_credentials_nothing_connects(secured: dict[str, ZenohOptions]) -> None:
    with pytest.raises(zenoh.ZError):
        zenoh.open(secured["anonymous"].config())
    wrong = Path(str(secured["observer"].password_file) + ".wrong")
    wrong.write_text("not-the-password\n")
    with pytest.raises(zenoh.ZError):
        zenoh.open(
            ZenohOptions(
                mode="client",
                connect=secured["observer"].connect,
                user="observer",
                password_file=wrong,
            ).config()
        )


def test_an_observer_reads_joint_states_but_cannot_command_or_reset(
    secured: dict[str, ZenohOptions],
) -> None:
    with open_session(secured["observer"]) as session:
        wait_for_services(session, "rrbot", ["sim", "controller"], timeout_s=30)
        arrived = threading.Event()
        states: list[sim.JointState] = []

        def on_state(sample: zenoh.Sample) -> None:
            states.append(decode(sample.payload.to_bytes(), sim.JointState))
            arrived.set()

        session.declare_subscriber(sim.JOINT_STATES.key_in("rrbot"), on_state)
        assert arrived.wait(10), "joint states reach the observer"
        latest = call(session, "rrbot", sim.LATEST_STATE, sim.LatestStateRequest())
        assert latest.seq >= states[0].seq
        with pytest.raises(NoReply):
            call(
                session,
                "rrbot",
                control.JOINT_VELOCITY,
                control.JointVelocityCommand(vq1=1.0, vq2=0.0, vq3=0.0),
                timeout_s=1.0,
            )
        with pytest.raises(NoReply):
            call(session, "rrbot", sim.RESET, sim.ResetRequest(q=[1.0, 1.0, 2.0]), timeout_s=1.0)
        with pytest.raises(NoReply):
            call(
                session,
                "rrbot",
                control.GAINS,
                control.GainsRequest(kp=[0.0, 0.0, 0.0]),
                timeout_s=1.0,
            )
    with open_session(secured["operator"]) as session:
        status = call(session, "rrbot", control.STATUS, control.StatusRequest())
        assert status.mode == "stop", "nothing the observer sent got through"
        assert status.command == [0.0, 0.0, 0.0], "nothing the observer sent got through"
        assert call(session, "rrbot", control.GAINS, control.GainsRequest()).kp == [
            50.0,
            20.0,
            10.0,
        ]
        assert status.position is not None
        assert status.position[2] == pytest.approx(1.0, abs=1e-3), "no reset"


def test_an_operator_commands_and_resets(secured: dict[str, ZenohOptions]) -> None:
    with open_session(secured["operator"]) as session:
        wait_for_services(session, "rrbot", ["sim", "controller"], timeout_s=30)
        reply = call(
            session,
            "rrbot",
            control.JOINT_VELOCITY,
            control.JointVelocityCommand(vq1=0.0, vq2=0.0, vq3=0.1),
        )
        assert reply.accepted
        assert reply.mode == "joint_velocity"
        reset = call(session, "rrbot", sim.RESET, sim.ResetRequest(q=[0.5, 1.0, 1.5]))
        assert reset.state is not None
        assert reset.state.position == pytest.approx([0.5, 1.0, 1.5])
        call(session, "rrbot", control.STOP, control.StopRequest())


def test_an_operator_cannot_publish_drive_commands_efforts_or_joint_states(
    secured: dict[str, ZenohOptions],
) -> None:
    """Operators command through the controller's queryables; the actuation streams come only
    from the velkin processes (the router drops an operator's puts)."""
    with open_session(secured["operator"]) as session:
        wait_for_services(session, "rrbot", ["sim", "controller"], timeout_s=30)
        before = call(session, "rrbot", sim.STATUS, sim.SimStatusRequest())
        rejected = call(session, "rrbot", control.STATUS, control.StatusRequest()).loop
        efforts = session.declare_publisher(sim.EFFORT.key_in("rrbot"))
        drives = session.declare_publisher(sim.DRIVE.key_in("rrbot"))
        states = session.declare_publisher(sim.JOINT_STATES.key_in("rrbot"))
        for _ in range(50):
            efforts.put(b"not even an effort")
            drives.put(b"not even a drive command")
            states.put(b"not even a state")
        time.sleep(1.0)
        after = call(session, "rrbot", sim.STATUS, sim.SimStatusRequest())
        status = call(session, "rrbot", control.STATUS, control.StatusRequest())
    assert after.efforts_rejected == before.efforts_rejected, "no operator effort arrived"
    assert status.loop.states_rejected == rejected.states_rejected, "no operator state arrived"


@pytest.mark.parametrize(
    ("user", "allowed"), [("velkin", True), ("observer", False), ("operator", False)]
)
def test_only_the_velkin_processes_declare_liveliness_tokens(
    secured: dict[str, ZenohOptions], user: str, allowed: bool
) -> None:
    """An observer holding `rrbot/alive/sim/<its id>` made a restarted simulator refuse to start;
    the router now drops a token an operator or observer declares (the velkin user's shows the
    test would see one)."""
    with open_session(secured[user]) as forger, open_session(secured["operator"]) as watcher:
        wait_for_services(watcher, "rrbot", ["sim"], timeout_s=30)
        forged = session_id(forger)
        token = forger.liveliness().declare_token(alive_key("rrbot", "sim", forged))
        # The router answers this query after the declaration sent before it on the same link:
        # a token it let through is in its table by the time the watcher asks.
        call(forger, "rrbot", sim.LATEST_STATE, sim.LatestStateRequest(), timeout_s=10)
        deadline = time.monotonic() + 5.0
        while True:
            sims = {source for _, source in alive_tokens(watcher, "rrbot", "sim", timeout_s=1.0)}
            if forged in sims or not allowed or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        assert (forged in sims) == allowed, sims
        assert sims - {forged}, "the real simulator's token is seen all along"
        del token


def make_certificates(tmp: Path) -> tuple[Path, Path, Path]:
    """A CA, and a certificate it signs for 127.0.0.1: (ca, certificate, key)."""
    if shutil.which("openssl") is None:
        pytest.skip("no openssl to make a test certificate with")

    def openssl(*words: str) -> None:
        subprocess.run(["openssl", *words], cwd=tmp, check=True, capture_output=True, timeout=60)

    tmp.mkdir(parents=True, exist_ok=True)
    openssl(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=velkin test CA",
    )
    openssl(
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "router.key",
        "-out",
        "router.csr",
        "-subj",
        "/CN=localhost",
    )
    (tmp / "san.ext").write_text("subjectAltName = IP:127.0.0.1, DNS:localhost\n")
    openssl(
        "x509",
        "-req",
        "-in",
        "router.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "router.pem",
        "-days",
        "2",
        "-extfile",
        "san.ext",
    )
    return tmp / "ca.pem", tmp / "router.pem", tmp / "router.key"


def test_tls_endpoints_carry_the_traffic_and_refuse_an_unknown_ca(tmp_path: Path) -> None:
    ca, certificate, key = make_certificates(tmp_path)
    endpoint = f"tls/127.0.0.1:{free_loopback_port()}"
    no_multicast = {"multicast": {"enabled": False}}
    router_config = tmp_path / "router.json5"
    router_config.write_text(
        json.dumps(
            {
                "mode": "router",
                "listen": {"endpoints": [endpoint]},
                "scouting": no_multicast,
                "transport": {
                    "link": {
                        "tls": {
                            "listen_certificate": str(certificate),
                            "listen_private_key": str(key),
                        }
                    }
                },
            }
        )
    )
    client_config = tmp_path / "client.json5"
    client_config.write_text(
        json.dumps(
            {
                "mode": "client",
                "connect": {"endpoints": [endpoint]},
                "scouting": no_multicast,
                "transport": {"link": {"tls": {"root_ca_certificate": str(ca)}}},
            }
        )
    )
    options = ZenohOptions(config_file=client_config)
    with Stack(options, log_dir=tmp_path / "logs") as stack:
        router = stack.start("router", "router", "--config", str(router_config), zenoh_flags=False)
        # A client gives up at once when nothing listens yet: start it once the router does.
        wait_for_router(endpoint, child=router, options=options, timeout_s=30)
        stack.start("kinematics", "kinematics")
        with open_session(options) as session:
            wait_for_services(session, "rrbot", ["kinematics"], timeout_s=30)
            reply = call(
                session, "rrbot", kinematics.JACOBIAN, kinematics.JacobianRequest(q=[0.3, 1.2, 1.0])
            )
            assert len(reply.jacobian) == 6
        other_ca, _, _ = make_certificates(tmp_path / "other")
        stranger = tmp_path / "stranger.json5"
        stranger.write_text(client_config.read_text().replace(str(ca), str(other_ca)))
        with pytest.raises(zenoh.ZError):
            zenoh.open(ZenohOptions(config_file=stranger).config())
