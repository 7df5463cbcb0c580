"""What `velkin foxglove` shows: a channel per key under the namespace, fed from the Zenoh
callback, and /tf, /robot_description, /commanded_twist, /scene (the obstacles) and /nearest_pair
(the segment between the nearest pair's witness points) computed on a thread of their own."""

from __future__ import annotations

import collections
import logging
import threading
import time

import foxglove
import msgspec
import zenoh
from foxglove import Channel, Schema

from velkin.process import RateLimitedLog
from velkin.recording.foxglove import (
    COMMANDED_TWIST_TOPIC,
    FRAME_TRANSFORMS,
    ROBOT_DESCRIPTION_TOPIC,
    SCENE_UPDATE,
    STRING,
    TF_TOPIC,
    FoxgloveScene,
    scene_of_robot,
)
from velkin.recording.foxglove_scene import (
    NEAREST_PAIR_TOPIC,
    SCENE_TOPIC,
    nearest_update,
    redraws,
    scene_update,
)
from velkin.schemas import TOPICS, json_schema_text, schema_for_key, sim
from velkin.schemas import foxglove as foxglove_schemas
from velkin.schemas.base import Message, decode, is_json
from velkin.schemas.controller import REFERENCE, ControllerReference, NearestPair
from velkin.schemas.scene import SCENE, SCENE_NOW, Scene, SceneRequest
from velkin.schemas.tool import TOOL, ToolState
from velkin.transport.rpc import NoReply, RemoteError, call

log = logging.getLogger("velkin.foxglove")

#: Keys beyond velkin's own topics get channels up to this many; more are counted, not shown.
MAX_CHANNELS = 512
TF_INTERVAL_S = 0.02  # how often the /tf thread turns the joint states received into transforms
TF_BACKLOG = 10_000  # joint states waiting for /tf at most; older ones are dropped
Pending = tuple[sim.JointState, int]  # a joint state and when it was received (ns)


def json_channel(topic: str, kind: type[Message] | None, context: foxglove.Context) -> Channel:
    """A JSON channel under the velkin schema of `kind` (schemaless JSON for None)."""
    schema = (
        None
        if kind is None
        else Schema(name=kind.__name__, encoding="jsonschema", data=json_schema_text(kind).encode())
    )
    return Channel(topic, schema=schema, message_encoding="json", context=context)


def foxglove_channel(topic: str, name: str, context: foxglove.Context) -> Channel:
    """A JSON channel under one of Foxglove's own schemas (velkin.schemas.foxglove)."""
    data = foxglove_schemas.schema_text(name).encode()
    schema = Schema(name=name, encoding="jsonschema", data=data)
    return Channel(topic, schema=schema, message_encoding="json", context=context)


class LiveChannels:
    """A channel per key under the namespace, fed from the Zenoh callback."""

    def __init__(self, namespace: str, context: foxglove.Context) -> None:
        self.namespace, self.context = namespace, context
        self.joint_states_key = sim.JOINT_STATES.key_in(namespace)
        self.counts: dict[str, int] = {}
        self.pending: collections.deque[Pending] = collections.deque(maxlen=TF_BACKLOG)
        self.tools: collections.deque[tuple[ToolState, int]] = collections.deque(maxlen=TF_BACKLOG)
        self.tool_key = TOOL.key_in(namespace)
        self.scene_key = SCENE.key_in(namespace)
        #: the scenes published (NS/sim/scene), for /scene
        self.scenes: collections.deque[tuple[Scene, int]] = collections.deque(maxlen=16)
        #: the nearest pair the references name, each time it is to be drawn again
        self.reference_key = REFERENCE.key_in(namespace)
        self.nearest: collections.deque[tuple[NearestPair | None, int]] = collections.deque(
            maxlen=16
        )
        self._nearest: NearestPair | None = None
        self.undecodable = RateLimitedLog(log, "samples that do not decode: not shown")
        self.unshown = RateLimitedLog(log, f"more than {MAX_CHANNELS} keys: samples not shown")
        self._lock = threading.Lock()
        self._channels: dict[str, tuple[Channel, type[Message] | None]] = {
            topic.key_in(namespace): (
                json_channel(f"/{topic.key_in(namespace)}", topic.message, context),
                topic.message,
            )
            for topic in TOPICS
        }

    def _channel(self, key: str) -> tuple[Channel, type[Message] | None] | None:
        with self._lock:
            found = self._channels.get(key)
            if found is None and len(self._channels) < MAX_CHANNELS:
                kind = schema_for_key(key, self.namespace)
                found = self._channels[key] = (json_channel(f"/{key}", kind, self.context), kind)
        return found

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh's callback: decode, log on the key's channel, keep joint states for /tf."""
        received_ns = time.time_ns()
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        found = self._channel(key)
        if found is None:
            self.unshown(key)
            return
        channel, kind = found
        try:
            message = decode(payload, kind) if kind is not None else None
        except msgspec.DecodeError as error:
            self.undecodable(f"{key}: {error}")
            return
        if kind is None and not is_json(payload):
            self.undecodable(f"{key}: not JSON")
            return
        channel.log(payload, log_time=received_ns)
        self.counts[key] = self.counts.get(key, 0) + 1
        if key == self.joint_states_key and isinstance(message, sim.JointState):
            self.pending.append((message, received_ns))
        elif key == self.tool_key and isinstance(message, ToolState):
            self.tools.append((message, received_ns))
        elif key == self.scene_key and isinstance(message, Scene):
            self.scenes.append((message, received_ns))
        elif (
            key == self.reference_key
            and isinstance(message, ControllerReference)
            and redraws(self._nearest, message.nearest)
        ):
            self._nearest = message.nearest
            self.nearest.append((message.nearest, received_ns))


class TfFeed:
    """`/tf` from the joint states LiveChannels keeps, and `/robot_description`."""

    def __init__(self, channels: LiveChannels, context: foxglove.Context) -> None:
        self.channels = channels
        self.tf = foxglove_channel(TF_TOPIC, FRAME_TRANSFORMS, context)
        self.description = foxglove_channel(ROBOT_DESCRIPTION_TOPIC, STRING, context)
        self.arrow = foxglove_channel(COMMANDED_TWIST_TOPIC, SCENE_UPDATE, context)
        self.obstacles = foxglove_channel(SCENE_TOPIC, SCENE_UPDATE, context)
        self.nearest = foxglove_channel(NEAREST_PAIR_TOPIC, SCENE_UPDATE, context)
        self._scene: tuple[Scene, int] | None = None  # the last, for a new /scene subscriber
        self._rescene = threading.Event()
        self.scene: FoxgloveScene | None = None
        self.sent = 0
        self.unfit = RateLimitedLog(log, "joint states of other joints than the robot's: no /tf")
        self.failed = RateLimitedLog(log, "/tf not served")
        self._describe = threading.Event()  # a client subscribed to /robot_description

    def subscribed(self, topic: str) -> None:
        """The server's on_subscribe: a new /robot_description subscriber gets it again."""
        if topic == ROBOT_DESCRIPTION_TOPIC:
            self._describe.set()
        elif topic == SCENE_TOPIC:
            self._rescene.set()

    def run(self, session: zenoh.Session, stop: threading.Event, *, timeout_s: float) -> None:
        """Until `stop`: learn the robot (sim/robot), then publish /tf every TF_INTERVAL_S."""
        while self.scene is None and not stop.wait(TF_INTERVAL_S):
            try:
                robot = call(
                    session,
                    self.channels.namespace,
                    sim.ROBOT,
                    sim.RobotRequest(),
                    timeout_s=timeout_s,
                )
                self.scene = scene_of_robot(robot)
            except (NoReply, RemoteError):
                continue
            except (ValueError, msgspec.DecodeError) as error:  # a reply not of a robot
                self.failed(f"the simulator's robot: {error}")
                continue
            self._describe.set()
            self._ask_scene(session, timeout_s)
            log.info("serving /tf, /robot_description and /scene of %s", robot.name)
        while not stop.wait(TF_INTERVAL_S):
            try:
                self.publish()
            except Exception as error:  # one bad batch must not end /tf for good: counted
                self.failed(f"{type(error).__name__}: {error}")

    def _ask_scene(self, session: zenoh.Session, timeout_s: float) -> None:
        """The scene in force when the face starts (one published before it is not heard)."""
        try:
            scene = call(
                session, self.channels.namespace, SCENE_NOW, SceneRequest(), timeout_s=timeout_s
            )
        except (NoReply, RemoteError):
            return
        if scene.obstacles:
            self.channels.scenes.appendleft((scene, time.time_ns()))

    def publish(self) -> None:
        """The description if it is due, the scene if it changed or was asked for, and the /tf
        of the joint states received since."""
        if self.scene is None:
            return
        if self._describe.is_set():
            self._describe.clear()
            self.description.log(self.scene.robot_description(), log_time=time.time_ns())
        scenes = self.channels.scenes
        for scene, received_ns in [scenes.popleft() for _ in range(len(scenes))]:
            if self._scene is None or scene.version >= self._scene[0].version:
                self._scene = (scene, received_ns)
                self._rescene.set()
        if self._rescene.is_set() and self._scene is not None:
            self._rescene.clear()
            scene, received_ns = self._scene
            update = scene_update(scene, self.scene.model.base_link, received_ns)
            self.obstacles.log(update, log_time=time.time_ns())
        changes = self.channels.nearest
        for nearest, received_ns in [changes.popleft() for _ in range(len(changes))]:
            update = nearest_update(nearest, self.scene.model.base_link, received_ns)
            self.nearest.log(update, log_time=received_ns)
        tools = self.channels.tools
        for tool, received_ns in [tools.popleft() for _ in range(len(tools))]:
            if self.arrow.has_sinks():
                self.arrow.log(self.scene.commanded_twist(tool), log_time=received_ns)
        pending = self.channels.pending
        states = [pending.popleft() for _ in range(len(pending))]
        if not states or not self.tf.has_sinks():
            return
        written, unfit = self.scene.transforms_of([s for s, _ in states])
        if unfit:
            self.unfit(f"{unfit}; the robot's are {self.scene.model.joint_names}")
        for index, data in written:
            self.tf.log(data, log_time=states[index][1])
        self.sent += len(written)
