"""The scene each joint state is in, for the law's distances: a state names the version of the
scene in force (JointState.scene), and the controller keeps clear of that one.

The simulator publishes a changed scene on NS/sim/scene before the state that names it, so it is
here, kept by version, when that state comes (taken only from the live simulator's session, as
its states are); one that did not come is asked for (sim/scene), once. A new simulator session
starts its versions at 0 again, so a version is that of its session. Only the obstacles change:
the arm's geometry and its own pairs are kept (CollisionModel.with_obstacles).
"""

from __future__ import annotations

import logging
import threading

import msgspec
import zenoh

from velkin.controller.keep_clear import warned
from velkin.controller.period import CoreBase
from velkin.process import RateLimitedLog
from velkin.schemas.base import decode
from velkin.schemas.scene import SCENE, SCENE_NOW, Scene, SceneRequest
from velkin.schemas.sim import JointState
from velkin.transport.rpc import RemoteError, call
from velkin.transport.streams import LiveSources, sample_source

log = logging.getLogger("velkin.controller")
#: Scenes kept by version, newest first: enough for changes that come faster than states.
KEPT = 16
ASK_TIMEOUT_S = 0.5


class SceneFollower:
    """Puts the scene a state names into the core's collision model before the law's update."""

    def __init__(
        self, session: zenoh.Session, namespace: str, core: CoreBase, sources: LiveSources
    ) -> None:
        self.session, self.namespace, self.core = session, namespace, core
        self.sources = sources  # the live simulator's sessions: a scene from no other is taken
        self.strangers = RateLimitedLog(log, "ignoring scenes not from the live simulator")
        self.version: tuple[str | None, int] = (None, 0)  # (simulator session, scene version)
        self._received: dict[int, Scene] = {}
        self._lock = threading.Lock()
        self.undecodable = RateLimitedLog(log, "ignoring scenes that do not decode")
        self.missing = RateLimitedLog(log, "a state names a scene not to be had: keeping the last")
        self.changes = 0
        self.subscriber = session.declare_subscriber(SCENE.key_in(namespace), self._on_scene)

    def _on_scene(self, sample: zenoh.Sample) -> None:
        if not self.sources.admit(sample_source(sample), self.strangers):
            return
        try:
            scene = decode(sample.payload.to_bytes(), Scene)
        except msgspec.DecodeError as error:
            self.undecodable(error)
            return
        with self._lock:
            self._received[scene.version] = scene
            for old in sorted(self._received)[:-KEPT]:
                del self._received[old]

    def follow(self, state: JointState, source: str | None) -> None:
        """Keep clear of the scene `state` is in (nothing to do while it is the last one)."""
        if self.core.collisions is None or (source, state.scene) == self.version:
            return
        if self.version[0] is None and state.scene == 0:
            self.version = (source, 0)  # the first simulator: its scene is the one started with
            return
        scene = None
        if source == self.version[0]:  # a change in the same run: published before this state
            with self._lock:
                scene = self._received.get(state.scene)
        if scene is None:  # not come, or a new simulator session: asked
            scene = self._ask()
        if scene is None or scene.version != state.scene:
            self.missing(f"state {state.seq} is in scene {state.scene}")
            return
        self.core.collisions = warned(self.core.collisions.with_obstacles(scene.obstacles))
        self.version, self.changes = (source, state.scene), self.changes + 1
        log.info("scene %d: %d obstacles", scene.version, len(scene.obstacles))

    def _ask(self) -> Scene | None:
        try:
            return call(
                self.session, self.namespace, SCENE_NOW, SceneRequest(), timeout_s=ASK_TIMEOUT_S
            )
        except (RemoteError, TimeoutError) as error:
            self.missing(error)
            return None
