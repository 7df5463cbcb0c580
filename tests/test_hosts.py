"""Several hosts: network namespaces joined by veth links, a router in one, the simulator in
another, kinematics and controller in a third; Task 3 across them, then link faults.

Skipped, with the reason, where this user may not create network namespaces.
"""

from __future__ import annotations

import json
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from netns import Topology, three_hosts

from velkin.stack.launch import Stack, velkin_command
from velkin.transport.session import ZenohOptions

HERE = Path(__file__).parent
PORT = 7447


def start_hosts(
    stack: Stack, net: Topology, *, clock: str, relay: bool = False, record: Path | None = None
) -> int | None:
    """Router, simulator, kinematics and controller on their hosts; the relay's pid if asked."""
    sim_link, ctl_link = net.links["sim"], net.links["ctl"]
    stack.start_command(
        "router",
        net.run_in(
            net.router,
            velkin_command(
                "router",
                "--listen",
                f"tcp/{sim_link.router_address}:{PORT}",
                "--listen",
                f"tcp/{ctl_link.router_address}:{PORT}",
                "--listen",
                f"tcp/127.0.0.1:{PORT}",
            ),
        ),
    )
    subprocess.run(
        net.run_in(
            net.router,
            [
                sys.executable,
                "-c",
                (
                    "from velkin.stack.launch import wait_for_router; "
                    f"wait_for_router('tcp/127.0.0.1:{PORT}')"
                ),
            ],
        ),
        check=True,
        timeout=60,
    )
    if record is not None:  # on the router's host: what crossed the links, for the record
        stack.start_command(
            "recorder",
            net.run_in(
                net.router,
                velkin_command(
                    "record",
                    "--output",
                    str(record),
                    "--mode",
                    "client",
                    "--connect",
                    f"tcp/127.0.0.1:{PORT}",
                ),
            ),
        )
    relay_pid = None
    ctl_router = f"tcp/{ctl_link.router_address}:{PORT}"
    if relay:
        child = stack.start_command(
            "relay",
            net.run_in(
                ctl_link.host,
                [
                    sys.executable,
                    str(HERE / "tcp_relay.py"),
                    "--listen",
                    f"127.0.0.1:{PORT}",
                    "--upstream",
                    f"{ctl_link.router_address}:{PORT}",
                    "--delay-ms",
                    "20",
                ],
            ),
        )
        relay_pid, ctl_router = child.process.pid, f"tcp/127.0.0.1:{PORT}"
        time.sleep(1.0)
    client = ["--mode", "client"]
    stack.start_command(
        "sim",
        net.run_in(
            sim_link.host,
            velkin_command(
                "sim",
                "--clock",
                clock,
                *client,
                "--connect",
                f"tcp/{sim_link.router_address}:{PORT}",
            ),
        ),
    )
    for name in ("kinematics", "controller"):
        stack.start_command(
            name, net.run_in(ctl_link.host, velkin_command(name, *client, "--connect", ctl_router))
        )
    return relay_pid


def drive(net: Topology, mode: str, *extra: str, timeout_s: float = 300) -> dict[str, Any]:
    """Run the driver in the router's namespace and return its report."""
    result = subprocess.run(
        net.run_in(
            net.router,
            [
                sys.executable,
                str(HERE / "netns_driver.py"),
                mode,
                "--mode",
                "client",
                "--connect",
                f"tcp/127.0.0.1:{PORT}",
                *extra,
            ],
        ),
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    report: dict[str, Any] = json.loads(result.stdout.strip().splitlines()[-1])
    return report


@pytest.mark.slow
def test_task3_across_three_hosts(tmp_path: Path) -> None:
    with three_hosts() as net, Stack(ZenohOptions(), log_dir=tmp_path / "logs") as stack:
        start_hosts(stack, net, clock="lockstep")
        figures = drive(net, "task3")

    print(
        f"\nTask 3 across hosts: vx/vy RMS {figures['rms_error_x_mm_s']:.3f} / "
        f"{figures['rms_error_y_mm_s']:.3f} mm/s, {figures['states']} states, "
        f"rest {figures['came_to_rest']}"
    )
    assert figures["rms_error_x_mm_s"] <= 1.0
    assert figures["rms_error_y_mm_s"] <= 1.0
    assert figures["came_to_rest"]
    assert figures["seq_gaps"] == 0
    assert figures["joint3_max_deviation_mm"] <= 1.0


@pytest.mark.slow
def test_delay_loss_and_a_cut_link_never_let_the_arm_run_away(tmp_path: Path) -> None:
    if shutil.which("nft") is None:
        pytest.skip("no `nft` command (nftables): cannot drop packets on the test link")
    with three_hosts() as net, Stack(ZenohOptions(), log_dir=tmp_path / "logs") as stack:
        relay = start_hosts(
            stack, net, clock="realtime", relay=True, record=tmp_path / "faults.mcap"
        )
        ctl = net.links["ctl"]
        in_ctl = " ".join(shlex.quote(w) for w in net.run_in(ctl.host, []))
        rules = tmp_path / "loss.nft"  # one packet in ten dropped at random, each way
        drop = "numgen random mod 10 == 0 drop"
        rules.write_text(
            "table inet velkin_loss {\n"
            f'  chain out {{ type filter hook output priority 0; oifname "{ctl.device}" {drop}; }}'
            "\n"
            f'  chain in {{ type filter hook input priority 0; iifname "{ctl.device}" {drop}; }}\n'
            "}\n"
        )
        plan = [
            {"name": "healthy", "seconds": 3.0},
            {
                "name": "20 ms delay, 10 % loss",
                "seconds": 5.0,
                "actions": [f"kill -USR1 {relay}", f"{in_ctl} nft -f {rules}"],
            },
            {
                "name": "healed",
                "seconds": 3.0,
                "recovery": True,
                "actions": [f"{in_ctl} nft delete table inet velkin_loss", f"kill -USR2 {relay}"],
            },
            {
                "name": "cut",
                "seconds": 3.0,
                "reaction": True,
                "actions": [f"{in_ctl} ip link set {ctl.device} down"],
            },
            {
                "name": "restored",
                "seconds": 8.0,
                "recovery": True,
                "actions": [f"{in_ctl} ip link set {ctl.device} up"],
            },
        ]
        plan_path = tmp_path / "plan.json"
        plan_path.write_text(json.dumps(plan))
        report = drive(net, "faults", "--plan", str(plan_path))
    phases = {p["name"]: p for p in report["phases"]}
    print("\n" + "\n".join(json.dumps(p) for p in report["phases"]))
    for phase in phases.values():
        # An effort applies for at most effort_valid_s (10 ms) past its state before only its
        # gravity part does: at the +-20 saturation that is at most ~0.1 rad/s of unwanted speed
        # on joint 1, ~0.15 m/s at the tool, over the commanded 0.05.
        assert phase["max_tool_speed_m_s"] <= 0.2, f"{phase['name']}: the tool ran away"
        assert phase["max_speed_ratio"] <= 1.0, f"{phase['name']}: a joint beyond its limit"
        assert phase["joint3_max_drop_mm"] < 5.0, f"{phase['name']}: joint 3 fell"
    assert phases["healthy"]["held_fraction"] < 0.25  # host stalls hold it now and then
    assert phases["healed"]["moving_again_after_s"] is not None, "moving again once the link heals"
    cut = phases["cut"]
    assert cut["held_after_cut_ms"] is not None
    assert cut["held_after_cut_ms"] < 300
    assert cut["final_tool_speed_m_s"] < 1e-3, "at rest while the link is down"
    assert phases["restored"]["moving_again_after_s"] is not None, (
        "and moving again once it is back"
    )
