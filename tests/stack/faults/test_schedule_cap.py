"""Scheduled commands cannot stall the loop or pile up: at most 1,000 wait (beyond, an error reply
says so), an update costs the same with 1,000 far ahead as with none, and a stop (or
controller/cancel) clears them. Before, the queue had no cap and was scanned whole at every
update: 15,000 commands at at_sim_time_s = 1e9 cut the loop from 745 to 150-240 states/s, and
nothing could cancel them. A real lockstep stack, measured by its own counters."""

from __future__ import annotations

import math
import time

import pytest
import zenoh
from stacks import ask

from velkin.controller.schedule import Schedule, ScheduleFull
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call

# Its figures are rates or times in wall time: it runs alone, after the parallel tests.
pytestmark = pytest.mark.serial

FAR = 1e9  # simulation seconds: never due
FULL = "1,000 commands are pending already, the most the controller keeps (1,000)"


def states_per_s(session: zenoh.Session, ns: str, wall_s: float = 2.0) -> float:
    """The simulator's periods per second of wall time over wall_s (lockstep: the loop's rate)."""
    first, started = call(session, ns, sim.STATUS, sim.SimStatusRequest()), time.monotonic()
    time.sleep(wall_s)
    last = call(session, ns, sim.STATUS, sim.SimStatusRequest())
    return (last.periods - first.periods) / (time.monotonic() - started)


def schedule(session: zenoh.Session, ns: str, count: int) -> tuple[list[int], list[str]]:
    """Submit `count` joint-velocity commands due at FAR: the accepted ones' numbers, and the
    refusals' texts."""
    accepted: list[int] = []
    refused: list[str] = []
    for i in range(count):
        body = {"velocity": [0.001 * (i % 7), 0.0, 0.0], "at_sim_time_s": FAR}
        ok, reply = ask(session, ns, "controller/joint_velocity", body)
        if ok:
            accepted.append(reply["command_id"])
        else:
            refused.append(reply["error"])
    return accepted, refused


def pending(session: zenoh.Session, ns: str) -> int:
    return call(session, ns, control.STATUS, control.StatusRequest()).pending_commands


def test_past_1000_pending_commands_are_refused_the_loop_keeps_its_rate_and_stop_clears_them(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    session, ns = stack_session, lockstep_stack.namespace
    call(session, ns, control.STOP, control.StopRequest())
    none_before = states_per_s(session, ns)
    accepted, refused = schedule(session, ns, 3_000)
    assert len(accepted) == 1_000
    assert len(refused) == 2_000
    assert all(text.startswith(FULL) for text in refused), refused[0]
    assert pending(session, ns) == 1_000
    ok, reply = ask(session, ns, "controller/joint_velocity", {"velocity": [0.1, 0.0, 0.0]})
    assert reply.get("error", "").startswith(FULL)
    assert not ok, "a command for now is refused too while 1,000 wait"
    with_pending = states_per_s(session, ns)
    stopped = call(session, ns, control.STOP, control.StopRequest())  # never refused
    assert stopped.cancelled == accepted, "a stop for now cancels every one scheduled ahead"
    deadline = time.monotonic() + 10  # the stop itself waits for the next control update
    while pending(session, ns) != 0:
        assert time.monotonic() < deadline, "nothing waits once the stop is in force"
        time.sleep(0.01)
    none_after = states_per_s(session, ns)
    # On a shared 2-core host the rate swings with the others' load between windows (97 to 285
    # states/s a few seconds apart, seen here): against the lower of the two windows around it,
    # half is far from the collapse there was (15,000 pending: 745 -> 150-240 states/s)
    baseline = min(none_before, none_after)
    print(
        f"\nstates/s: {none_before:.0f} with none pending, {with_pending:.0f} with 1,000 at "
        f"1e9 s, {none_after:.0f} with none again"
    )
    assert with_pending >= 0.5 * baseline, "the loop's rate does not collapse"
    status = call(session, ns, control.STATUS, control.StatusRequest())
    assert status.mode == "stop"


def test_cancel_drops_pending_commands_by_number_or_all(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    session, ns = stack_session, lockstep_stack.namespace
    accepted, _ = schedule(session, ns, 5)
    some = call(session, ns, control.CANCEL, control.CancelRequest(command_ids=accepted[1:3]))
    assert some.cancelled == accepted[1:3]
    assert some.pending_commands == 3
    again = call(session, ns, control.CANCEL, control.CancelRequest(command_ids=accepted[1:2]))
    assert again.cancelled == [], "a number no longer pending is left out"
    rest = call(session, ns, control.CANCEL, control.CancelRequest())
    assert rest.cancelled == [accepted[0], *accepted[3:]]
    assert rest.pending_commands == pending(session, ns) == 0


def test_the_due_ones_are_put_in_force_in_the_order_they_came_whatever_their_times() -> None:
    """As the list did: at one update, every due submission, by number (a late one for a time
    already past comes after one for now given before it)."""
    schedule = Schedule(limit=4)
    ran: list[int] = []
    for at in (0.5, None, 0.2, 2.0):
        schedule.submit(lambda: None, at)
    with pytest.raises(ScheduleFull, match="4 commands are pending already"):
        schedule.submit(lambda: None, 0.1)
    assert schedule.submit(lambda: None, None, always=True) == 5, "a stop is never refused"
    schedule.run_due(0.1, lambda s: ran.append(s.command_id))
    assert ran == [2, 5]
    schedule.run_due(0.5 - 1e-12, lambda s: ran.append(s.command_id))  # within the tolerance
    assert ran == [2, 5, 1, 3]
    assert schedule.cancel(scheduled_before=math.inf) == [4]
    assert len(schedule) == 0
