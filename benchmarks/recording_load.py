"""What a recording keeps of an interactive session on a busy machine, on each clock.

    python benchmarks/recording_load.py [--seconds 300] [--busy-normal 1] [--busy-rt 1]
                                        [--recorder-share 1] [--teleop] [--robot rrbot] [--json]

Each run is tests/support/loaded_session.py's session: `velkin up` with a recorder (nice 10, its
default), beside --busy-normal busy processes at normal priority and --busy-rt at SCHED_FIFO 10
(root), a user changing the command every 0.5 s and a flood of 200 undecodable requests a second,
for --seconds; with --recorder-share below 1 the recorder itself runs only that share of the time
(SIGSTOP and SIGCONT in turn), a recorder starved outright. With --teleop a person's
`velkin teleop` runs too, typed into through a pseudo-terminal (a key every 0.25 s: every
direction and back, then a stop), and quits on q at the end. Then the file alone says what it
kept: messages missing by seq per stream, the recorder's own gaps and drops, and how much of the
session it covers. The runs, in one go:
- lockstep --max-rtf 1 (--max-rtf), the simulator waiting for its recorder (the default);
- the baseline: the same with --recorder-wait-s 0, a simulator that does not wait;
- realtime, `velkin up`'s default --rt-priority 20 for the loop threads, the recorder at nice 10.
--clock runs one clock's alone.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import asdict, replace
from pathlib import Path

from stats import print_json, print_table

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "support"))
from loaded_session import Kept, Load, can_take_sched_fifo, recorded_session

from velkin.robot.selection import RobotChoice
from velkin.stack.launch import free_loopback_port
from velkin.stack.up import UpConfig

RUNS = {
    "lockstep, waiting for the recorder": {"clock": "lockstep", "max_rtf": 1.0},
    "lockstep --recorder-wait-s 0 (baseline)": {
        "clock": "lockstep",
        "max_rtf": 1.0,
        "recorder_wait_s": 0.0,
    },
    "realtime --rt-priority 20": {"clock": "realtime", "rt_priority": 20},
}


def row(kept: Kept) -> str:
    missing = ", ".join(f"{t.rsplit('/', 1)[-1]} {n}" for t, n in kept.missing.items())
    return (
        f"{kept.missing_total:7d} missing ({missing}); recorder gaps {kept.recorder_gaps}, "
        f"dropped {kept.recorder_dropped}; {kept.states} states over {kept.recorded_s:.0f} s of "
        f"a {kept.seconds:.0f} s session; the simulator stood for it {kept.sim_waits} times "
        f"(gave it up {kept.sim_timeouts}); run metadata {'kept' if kept.run_metadata else 'LOST'}"
        f"; {kept.bad_requests} bad requests"
        + (
            f"; {kept.keys_typed} keys typed into teleop ({kept.teleop_said!r})"
            if kept.keys_typed
            else ""
        )
    )


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=300.0, help="each session's length")
    parser.add_argument("--busy-normal", type=int, default=1)
    parser.add_argument("--busy-rt", type=int, default=1, help="at SCHED_FIFO 10 (root)")
    parser.add_argument(
        "--recorder-share",
        type=float,
        default=1.0,
        help="the share of each 0.2 s the recorder may run (default: 1, left alone)",
    )
    parser.add_argument("--clock", choices=("lockstep", "realtime"), help="this clock's runs only")
    parser.add_argument(
        "--max-rtf",
        type=float,
        default=1.0,
        help="the lockstep runs' speed cap (default: 1, interactive; 0: as fast as they go)",
    )
    parser.add_argument(
        "--teleop", action="store_true", help="velkin teleop typed into as well (a pty)"
    )
    parser.add_argument(
        "--recorder-rt-priority",
        type=int,
        default=0,
        metavar="N",
        help="the realtime run's recorder under SCHED_FIFO N, between the busy work's (10) and "
        "the loop's (20): what docs/recordings.md tells a machine with other real-time work "
        "(default: 0, niced)",
    )
    parser.add_argument("--robot", default="rrbot")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.busy_rt and not can_take_sched_fifo():
        parser.error("--busy-rt needs SCHED_FIFO (root); give --busy-rt 0")
    if not 0 < args.recorder_share <= 1:
        parser.error("--recorder-share must be in (0, 1]")
    load = Load(
        seconds=args.seconds,
        busy_normal=args.busy_normal,
        busy_rt=args.busy_rt,
        recorder_share=args.recorder_share,
        teleop=args.teleop,
    )
    results: dict[str, Kept] = {}
    with tempfile.TemporaryDirectory(prefix="velkin-recording-load-") as folder:
        for name, fields in RUNS.items():
            if args.clock is not None and fields["clock"] != args.clock:
                continue
            print(f"{name}: {args.seconds:.0f} s ...", file=sys.stderr, flush=True)
            config = UpConfig(
                listen=f"tcp/127.0.0.1:{free_loopback_port()}",
                robot=RobotChoice(robot=args.robot),
                log_dir=Path(folder) / "logs" / str(len(results)),
            )
            config = replace(config, **fields)  # type: ignore[arg-type]
            if config.clock == "lockstep":
                config = replace(config, max_rtf=args.max_rtf or None)
            else:
                config = replace(config, recorder_rt_priority=args.recorder_rt_priority)
            results[name] = recorded_session(config, load, Path(folder) / f"{len(results)}.mcap")
    if args.json:
        print_json({name: asdict(kept) for name, kept in results.items()})
        return 0
    print_table(
        f"What the recording kept of a {args.seconds:.0f} s session on {args.robot}, beside "
        f"{args.busy_normal} busy process(es) at normal and {args.busy_rt} at real-time priority"
        f", the recorder running {args.recorder_share:.0%} of the time",
        [(name, row(kept)) for name, kept in results.items()],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
