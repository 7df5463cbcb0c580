"""Lockstep never outruns its recorders (sim.pacing.RecorderPace), on the real simulator: it
stands at `recorder_window` periods ahead of what a recorder has written, runs on as the recorder
reports, gives up one that writes nothing for recorder_wait_s (until it catches up), and forgets
one that leaves."""

from __future__ import annotations

import threading
import time

from velkin.schemas.sim import EffortCommand, JointState
from velkin.schemas.trace import RecorderProgress
from velkin.sim.config import SimConfig
from velkin.sim.physics import Physics
from velkin.sim.simulator import Simulator

WINDOW = 20


def lockstep(wait_s: float = 30.0, live: set[str] | None = None) -> tuple[Simulator, Physics]:
    physics = Physics()
    config = SimConfig(clock="lockstep", recorder_window=WINDOW, recorder_wait_s=wait_s)
    known = {"rec"} if live is None else live
    simulator = Simulator(physics, config, lambda _: None, is_recorder=known.__contains__)
    return simulator, physics


def answer(simulator: Simulator, times: int) -> int:
    """Send the command each latest state asks for, `times` times: the periods that ran."""
    before = simulator.seq
    for _ in range(times):
        simulator.on_effort(EffortCommand(seq=simulator.seq, stamp_ns=0, effort=[0.0, 0.0, 9.81]))
    return simulator.seq - before


def report(simulator: Simulator, seq: int | None, *, source: str = "rec", **kw: bool) -> None:
    simulator.on_recorder_progress(source, RecorderProgress(state_seq=seq, **kw))


def test_with_no_recorder_lockstep_runs_as_the_commands_come() -> None:
    simulator, physics = lockstep()
    with physics:
        assert answer(simulator, 3 * WINDOW) == 3 * WINDOW


def test_it_stands_a_window_ahead_of_what_the_recorder_wrote_and_runs_on_as_it_writes() -> None:
    simulator, physics = lockstep()
    with physics:
        answer(simulator, 5)
        report(simulator, None)  # a recorder that has written nothing yet: followed from here
        assert answer(simulator, 3 * WINDOW) == WINDOW, "stands at the window"
        assert simulator.status().recorder_waits == 1
        report(simulator, 5 + 7)  # it wrote 7 more states: the command in runs at once
        assert simulator.seq == 5 + WINDOW + 1
        assert answer(simulator, 10) == 6, "and the next ones up to the window"
        assert simulator.seq == 5 + 7 + WINDOW
        report(simulator, simulator.seq)
        assert answer(simulator, WINDOW - 1) == WINDOW - 1
        status = simulator.status()
        assert (status.recorder_waits, status.recorder_timeouts, status.standing) == (2, 0, False)


def test_a_recorder_that_leaves_or_whose_token_goes_is_not_waited_for() -> None:
    live = {"a", "b"}
    simulator, physics = lockstep(live=live)
    with physics:
        report(simulator, None, source="a")
        report(simulator, None, source="b")
        assert answer(simulator, 2 * WINDOW) == WINDOW
        report(simulator, simulator.seq, source="a", leaving=True)
        assert answer(simulator, 5) == 0, "b still holds it"
        live.discard("b")  # b's liveliness token is gone (killed)
        assert answer(simulator, 2 * WINDOW) == 2 * WINDOW


def test_a_recorder_that_writes_nothing_for_wait_s_is_given_up_until_it_catches_up() -> None:
    simulator, physics = lockstep(wait_s=0.3)
    stop = threading.Event()
    runner = threading.Thread(target=simulator.run, args=(stop,), daemon=True)
    with physics:
        try:
            runner.start()
            report(simulator, None)
            started = time.monotonic()
            answer(simulator, WINDOW)
            stood_at = simulator.seq
            answer(simulator, 1)  # stands; the lockstep watch runs it once wait_s has passed
            while simulator.seq == stood_at and time.monotonic() - started < 5.0:
                time.sleep(0.01)
            gave_up_after = time.monotonic() - started
            assert simulator.seq == stood_at + 1, "ran on without the frozen recorder"
            assert 0.3 <= gave_up_after < 1.0
            assert answer(simulator, 3 * WINDOW) == 3 * WINDOW, "and no longer waits for it"
            assert simulator.status().recorder_timeouts == 1
            report(simulator, simulator.seq - 2 * WINDOW)  # it writes again, far behind
            assert answer(simulator, WINDOW) == WINDOW, "given up until it catches up"
            report(simulator, simulator.seq - 5)  # within the window: waited for again
            assert answer(simulator, 2 * WINDOW) == WINDOW - 5
        finally:
            stop.set()
            runner.join()


def test_the_realtime_clock_never_waits_for_a_recorder() -> None:
    states: list[JointState] = []
    with Physics() as physics:
        config = SimConfig(clock="realtime", recorder_window=1)
        simulator = Simulator(physics, config, states.append, is_recorder=lambda _: True)
        report(simulator, None)
        for _ in range(5):
            simulator.period()
        assert simulator.seq == 5
        assert simulator.status().recorder_waits == 0


def test_a_recorder_reports_well_within_the_simulators_window() -> None:
    """A recorder that keeps up reports before the simulator reaches its window (a quarter of
    it: the recorder cannot import the simulator's config, so this ties the two numbers)."""
    from velkin.recording.progress import REPORT_EVERY_STATES

    assert SimConfig().recorder_window >= 4 * REPORT_EVERY_STATES
