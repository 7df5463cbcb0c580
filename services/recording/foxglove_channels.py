"""The recorder's Foxglove channels (velkin.recording.foxglove says what they hold), written by
the sink's writer thread beside each batch of samples it writes.

They start once the recorder knows the robot (the simulator's sim/robot reply): joint states
written before that have no /tf. A joint state of other joints than the robot's (another stack
on the namespace) gets none either, counted and logged at most once a second, and the
recording goes on. /tf is written in batches of up to BATCH_STATES joint states (at most
BATCH_NS after the first of them came), each message at its joint state's log time.
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Sequence

import msgspec
from mcap.writer import Writer

from velkin.process import RateLimitedLog
from velkin.recording.foxglove import (
    COMMANDED_TWIST_TOPIC,
    FRAME_TRANSFORMS,
    MAX_NS,
    ROBOT_DESCRIPTION_TOPIC,
    SCENE_UPDATE,
    STRING,
    TF_TOPIC,
    FoxgloveScene,
)
from velkin.recording.foxglove_scene import (
    NEAREST_PAIR_TOPIC,
    SCENE_TOPIC,
    nearest_update,
    redraws,
    scene_update,
)
from velkin.schemas import foxglove as foxglove_schemas
from velkin.schemas import sim
from velkin.schemas.base import Message, StampNs, decode
from velkin.schemas.controller import REFERENCE, NearestPair
from velkin.schemas.scene import SCENE, Scene
from velkin.schemas.tool import TOOL, ToolState

log = logging.getLogger("velkin.recorder")

Entry = tuple[str, bytes, int]  # key, payload, received_ns (as the sink queues them)
#: /tf is computed for joint states in batches (numpy's cost per call dominates one state's:
#: 120 us for one rrbot state, 16 us each in a batch of 50), at most this many or this old
BATCH_STATES = 50
BATCH_NS = 50_000_000
#: a reference that names a nearest pair (most name none: `"nearest":null`)
NAMES_A_PAIR = re.compile(rb'"nearest"\s*:\s*\{')


class _Positions(Message, kw_only=True):
    """What /tf needs of a joint state."""

    stamp_ns: StampNs
    name: list[str] = msgspec.field(default_factory=list)
    position: list[float]


class _Nearest(Message, kw_only=True):
    """What /nearest_pair needs of a reference."""

    nearest: NearestPair | None = None


class FoxgloveChannels:
    """/tf, /robot_description, /commanded_twist, /scene and /nearest_pair in one MCAP writer,
    for one namespace (/nearest_pair's channel from its first message: a run that keeps no
    distances has none)."""

    def __init__(self, writer: Writer, namespace: str, scene: FoxgloveScene) -> None:
        self.writer, self.scene = writer, scene
        self.joint_states_key = sim.JOINT_STATES.key_in(namespace)
        self.tool_key = TOOL.key_in(namespace)
        self.scene_key = SCENE.key_in(namespace)
        self.reference_key = REFERENCE.key_in(namespace)
        self._nearest: NearestPair | None = None  # the last drawn
        self.counts: dict[str, int] = {}
        self.unfit = 0  # joint states of other joints than the robot's
        self._pending: list[tuple[_Positions, int]] = []  # joint states waiting for their /tf
        self._report_unfit = RateLimitedLog(log, "joint states of other joints: no /tf for them")
        self._schemas: dict[str, int] = {}
        self._channels = {
            topic: self._register(topic, name)
            for topic, name in (
                (TF_TOPIC, FRAME_TRANSFORMS),
                (ROBOT_DESCRIPTION_TOPIC, STRING),
                (COMMANDED_TWIST_TOPIC, SCENE_UPDATE),
                (SCENE_TOPIC, SCENE_UPDATE),
            )
        }

    def _register(self, topic: str, name: str) -> int:
        if name not in self._schemas:
            text = foxglove_schemas.schema_text(name).encode()
            self._schemas[name] = self.writer.register_schema(name, "jsonschema", text)
        return self.writer.register_channel(topic, "json", self._schemas[name])

    def write_description(self, now_ns: int) -> None:
        self._add(ROBOT_DESCRIPTION_TOPIC, self.scene.robot_description(), now_ns, now_ns)

    def write(self, entries: Sequence[Entry]) -> None:
        """The /tf of every joint state in `entries`, the arrow of every tool state, the
        obstacles of every scene."""
        states: list[tuple[_Positions, int]] = []
        for key, payload, received_ns in entries:
            try:
                if key == self.joint_states_key:
                    states.append((decode(payload, _Positions), received_ns))
                elif key == self.tool_key:
                    tool = decode(payload, ToolState)
                    data = self.scene.commanded_twist(tool)
                    self._add(COMMANDED_TWIST_TOPIC, data, received_ns, tool.stamp_ns)
                elif key == self.scene_key:
                    scene = decode(payload, Scene)
                    data = scene_update(scene, self.scene.model.base_link, received_ns)
                    self._add(SCENE_TOPIC, data, received_ns, received_ns)
                elif key == self.reference_key:
                    self._write_nearest(payload, received_ns)
            except msgspec.DecodeError:
                continue  # the sink has recorded it as it came; nothing to draw from it
        self._pending += states
        if self._pending and (
            len(self._pending) >= BATCH_STATES or time.time_ns() - self._pending[0][1] >= BATCH_NS
        ):
            self.flush()

    def _write_nearest(self, payload: bytes, received_ns: int) -> None:
        """The nearest pair's segment where a reference's is to be drawn again (a reference
        that names none is not decoded: most periods of most runs)."""
        nearest = decode(payload, _Nearest).nearest if NAMES_A_PAIR.search(payload) else None
        if not redraws(self._nearest, nearest):
            return
        self._nearest = nearest
        if NEAREST_PAIR_TOPIC not in self._channels:
            self._channels[NEAREST_PAIR_TOPIC] = self._register(NEAREST_PAIR_TOPIC, SCENE_UPDATE)
        data = nearest_update(nearest, self.scene.model.base_link, received_ns)
        self._add(NEAREST_PAIR_TOPIC, data, received_ns, received_ns)

    def flush(self) -> None:
        """Write the /tf of the joint states waiting (the sink calls it before it finishes)."""
        states, self._pending = self._pending, []
        self._write_transforms(states)

    def _write_transforms(self, states: list[tuple[_Positions, int]]) -> None:
        written, unfit = self.scene.transforms_of([s for s, _ in states])
        if unfit:
            self.unfit += unfit
            self._report_unfit(
                f"{self.unfit} so far; the robot's are {self.scene.model.joint_names}"
            )
        for index, data in written:
            state, received_ns = states[index]
            self._add(TF_TOPIC, data, received_ns, state.stamp_ns)

    def _add(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        sequence = self.counts.get(topic, 0)
        self.writer.add_message(
            self._channels[topic],
            log_time=log_time_ns,
            data=data,
            publish_time=publish_time_ns if 0 <= publish_time_ns < MAX_NS else log_time_ns,
            sequence=sequence & 0xFFFFFFFF,
        )
        self.counts[topic] = sequence + 1
