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
from paths import SUPPORT

from velkin.stack.launch import Stack, velkin_command
from velkin.transport.session import ZenohOptions

HERE = SUPPORT
PORT = 7447


def start_hosts(
    stack: Stack, net: Topology, *, clock: str, relay: bool = False, record: Path | None = None
) -> int | None:
    """Router, simulator, kinematics and controller on their hosts; the relay's pid if asked."""
    sim_link, ctl_link = net.links["sim"], net.links["ctl"]
    # realtime: the router is the wire too (as the relay below): at normal priority beside three
    # SCHED_FIFO processes on 2 cores it was starved long enough for the simulator to hold the arm
    wire = ["chrt", "--fifo", "10"] if clock == "realtime" else []
    stack.start_command(
        "router",
        net.run_in(
            net.router,
            wire
            + velkin_command(
                "router",
                "--listen",
                f"tcp/{sim_link.router_address}:{PORT}",
                "--listen",
                f"tcp/{ctl_link.router_address}:{PORT}",
                "--listen",
                f"udp/{ctl_link.router_address}:{PORT}",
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
    rt = ["--rt-priority", "20"] if clock == "realtime" else []  # as `velkin up` runs them
    ctl_router = [f"tcp/{ctl_link.router_address}:{PORT}"]
    ctl_mode = ["--mode", "client"]
    if relay:
        child = stack.start_command(
            "relay",
            net.run_in(
                ctl_link.host,
                [  # the wire, not a process the machine's load may starve
                    "chrt",
                    "--fifo",
                    "10",
                    sys.executable,
                    str(HERE / "link_relay.py"),
                    "--listen",
                    f"127.0.0.1:{PORT}",
                    "--upstream",
                    f"{ctl_link.router_address}:{PORT}",
                    "--delay-ms",
                    "20",
                ],
            ),
        )
        # The controller's host as a deployment over a lossy link would run it: kinematics and
        # controller are peers that reach each other on their loopback, and the router over TCP
        # (commands, queries) and UDP (the best-effort streams) beside it; a client would open
        # one link only (eclipse-zenoh/zenoh#2142).
        relay_pid, ctl_mode = child.process.pid, []
        ctl_router = [f"tcp/127.0.0.1:{PORT}", f"udp/127.0.0.1:{PORT}"]
        time.sleep(1.0)
    stack.start_command(
        "sim",
        net.run_in(
            sim_link.host,
            velkin_command(
                "sim",
                "--clock",
                clock,
                *rt,
                "--mode",
                "client",
                "--connect",
                f"tcp/{sim_link.router_address}:{PORT}",
            ),
        ),
    )
    connect = [word for endpoint in ctl_router for word in ("--connect", endpoint)]
    for name in ("kinematics", "controller"):
        flags = rt if name == "controller" else []
        stack.start_command(
            name, net.run_in(ctl_link.host, velkin_command(name, *flags, *ctl_mode, *connect))
        )
    return relay_pid


def drive(
    net: Topology, mode: str, *extra: str, timeout_s: float = 300, fifo: int | None = None
) -> dict[str, Any]:
    """Run the driver in the router's namespace (under SCHED_FIFO `fifo` if given) and return
    its report."""
    result = subprocess.run(
        net.run_in(
            net.router,
            [
                *(["chrt", "--fifo", str(fifo)] if fifo is not None else []),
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


@pytest.mark.root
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


def loss_rules(path: Path, device: str, percent: int) -> Path:
    """nftables rules dropping `percent` % of the packets each way on a device, at random."""
    drop = f"numgen random mod 100 < {percent} drop" if percent < 100 else "drop"
    path.write_text(
        "table inet velkin_loss {\n"
        f'  chain out {{ type filter hook output priority 0; oifname "{device}" {drop}; }}\n'
        f'  chain in {{ type filter hook input priority 0; iifname "{device}" {drop}; }}\n'
        "}\n"
    )
    return path


@pytest.mark.root
@pytest.mark.slow
@pytest.mark.serial  # a realtime stack: beside the Panda's demo on the other worker, the host
# itself fell behind (1,435 states in the 2 s healthy phase, 17 % of them held)
def test_delay_loss_and_a_cut_link_never_let_the_arm_run_away(tmp_path: Path) -> None:
    if shutil.which("nft") is None:
        pytest.skip("no `nft` command (nftables): cannot drop packets on the test link")
    with three_hosts() as net, Stack(ZenohOptions(), log_dir=tmp_path / "logs") as stack:
        relay = start_hosts(
            stack, net, clock="realtime", relay=True, record=tmp_path / "faults.mcap"
        )
        ctl = net.links["ctl"]
        in_ctl = " ".join(shlex.quote(w) for w in net.run_in(ctl.host, []))

        def lose(percent: int) -> list[str]:
            rules = loss_rules(tmp_path / f"loss{percent}.nft", ctl.device, percent)
            return [f"{in_ctl} nft -f {rules}"]

        heal = [f"{in_ctl} nft delete table inet velkin_loss"]
        delay, no_delay = [f"kill -USR1 {relay}"], [f"kill -USR2 {relay}"]
        plan = [  # a second to settle first: a full suite's host once stalled 1 s at the start
            {"name": "settling", "seconds": 1.0},
            {"name": "healthy", "seconds": 1.5},
            {"name": "20 ms delay", "seconds": 2.0, "actions": delay},
            {"name": "10 % loss", "seconds": 2.0, "actions": no_delay + lose(10)},
            {"name": "20 ms delay, 10 % loss", "seconds": 3.0, "actions": delay},
            {"name": "30 % loss", "seconds": 2.0, "actions": no_delay + heal + lose(30)},
            {"name": "healed", "seconds": 1.5, "recovery": True, "actions": heal},
            {"name": "500 ms cut", "seconds": 0.5, "reaction": True, "actions": lose(100)},
            {"name": "restored", "seconds": 1.5, "recovery": True, "actions": heal},
        ]
        plan_path = tmp_path / "plan.json"
        plan_path.write_text(json.dumps(plan))
        # The operator is another machine: here it shares 2 cores with four SCHED_FIFO processes,
        # and this kernel does not throttle them (sched_rt_runtime_us = its period). At normal
        # priority it was starved for seconds in 2 runs of 3 in a slow spell: its 3 s phase took
        # 7.4 s, its renewals lapsed and the tool stopped (RMS 29 mm/s); its `nft` cut came late.
        # Below the wire (10) and the loop (20), above the recorder and the rest.
        report = drive(net, "faults", "--plan", str(plan_path), fifo=5)
    phases = {p["name"]: p for p in report["phases"]}
    print("\n" + "\n".join(json.dumps(p) for p in report["phases"]))
    for phase in phases.values():
        assert phase["max_tool_speed_m_s"] <= 0.2, f"{phase['name']}: the tool ran away"
        assert phase["max_speed_ratio"] <= 1.0, f"{phase['name']}: a joint beyond its limit"
        assert phase["joint3_max_drop_mm"] < 5.0, f"{phase['name']}: joint 3 fell"
    for name in ("healthy", "20 ms delay", "10 % loss", "20 ms delay, 10 % loss", "30 % loss"):
        # Commands get through well within valid_s: held only by a stall of this loaded host
        # (seen up to 1.6 % of a phase), never by the link.
        assert phases[name]["held_fraction"] < 0.05, f"{name}: held"
    assert phases["20 ms delay, 10 % loss"]["rms_error_mm_s"] <= 5.0, "not tracking"
    # At 30 % loss the operator's renewals (reliable, over TCP) now and then lapse: the tool
    # slows (RMS 0.001 to 15 mm/s over runs), and on picking up again its ramp overshoots by
    # the acceleration limit times the loop's latency (up to 77 mm/s at 50 in one run); the
    # bound above (0.2 m/s) is what the test holds it to.
    cut = phases["500 ms cut"]
    assert cut["held_after_cut_ms"] is not None, "held while the link is cut"
    assert cut["held_after_cut_ms"] < 300
    moving = phases["restored"]["moving_again_after_s"]
    assert moving is not None, "moving again once the link is back"
    assert moving <= 0.2
