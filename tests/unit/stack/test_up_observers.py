"""`velkin up`'s observers as it starts them: the recorder niced by default, or under SCHED_FIFO
at --recorder-rt-priority N for a machine with other real-time work (that the recorder takes the
priority it is given: tests/stack/faults/test_realtime_priority.py)."""

from __future__ import annotations

import argparse
from pathlib import Path

from velkin.stack.up import UpConfig, add_arguments


def recorder_words(config: UpConfig) -> list[str]:
    return next(words for name, words in config.observers if name == "recorder")


def test_the_recorder_is_niced_unless_given_a_real_time_priority() -> None:
    niced = UpConfig(record=Path("run.mcap"))
    assert recorder_words(niced) == ["record", "--output", "run.mcap"]
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--record", "run.mcap", "--recorder-rt-priority", "15"])
    assert args.recorder_rt_priority == 15
    given = UpConfig(record=Path("run.mcap"), recorder_rt_priority=args.recorder_rt_priority)
    assert recorder_words(given) == ["record", "--output", "run.mcap", "--rt-priority", "15"]
    assert parser.parse_args([]).recorder_rt_priority == 0, "niced by default"
