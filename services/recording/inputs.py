"""The inputs of a recorded run, and where each took effect: every command and gains change the
controller took (its trace, with the reply's command_id) and every reset (a new epoch in the
joint states). A command took effect at the first reference that names its command_id, a reset
at the first state of its epoch; `velkin resim` gives each again at that same state. And the
scene the run had (NS/sim/scene), written back as a scene file for the new stack (scene_file).
"""

from __future__ import annotations

import itertools
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from velkin.recording.mcap_io import Run, load_run
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.base import Endpoint, Request, decode
from velkin.schemas.scene import SCENE_CHANGE, Scene, SceneChange
from velkin.schemas.trace import ServiceCall

RESET, COMMAND, SCENE = 1, 0, -1  # at one state: a scene change, a command, then a reset
COMMANDS: dict[str, Endpoint[Any, Any]] = {
    e.key: e for e in (*control.ENDPOINTS, SCENE_CHANGE) if e.actuates
}


@dataclass(frozen=True)
class Input:
    """One input of a recorded run, and where it took effect."""

    seq: int  # the state it took effect at
    order: int  # COMMAND or RESET: their order at the same state
    key: str  # the endpoint's key below the namespace
    request: Request
    stand_s: float  # the simulation time to stand at before giving it (the state before)
    sim_time_s: float  # the simulation time it took effect at

    def describe(self) -> str:
        body = msgspec.json.encode(self.request).decode()
        return f"t = {self.sim_time_s:.3f} s (state {self.seq}): {self.key} {body}"


def _command_inputs(run: Run, period_s: float) -> tuple[list[Input], list[str]]:
    """The controller's commands and gains changes, where each took effect; and those that
    never did (the recording ended first) or cannot be placed."""
    times = {s.seq: s.sim_time_s for s in run.states}
    taken: list[Input] = []
    missed: list[str] = []
    references = sorted(run.references, key=lambda r: r.seq)
    for call in sorted(run.calls, key=lambda c: c.stamp_ns):
        key = f"{call.service}/{call.query}"
        endpoint = COMMANDS.get(key)
        if endpoint is None or call.error is not None:
            continue
        command_id = _command_id(call)
        if command_id is None:  # a read of the gains
            continue
        try:
            request = msgspec.structs.replace(
                decode(bytes(call.request) or b"{}", endpoint.request), at_sim_time_s=None
            )
        except msgspec.DecodeError as error:  # a recording is untrusted
            missed.append(f"{key} (command {command_id}) cannot be read: {error}")
            continue
        first = next((r for r in references if r.command_id >= command_id), None)
        if first is None:
            missed.append(f"{key} (command {command_id}) never took effect in the recording")
            continue
        stand = times.get(first.seq - 1, first.sim_time_s - period_s)
        taken.append(Input(first.seq, COMMAND, key, request, stand, first.sim_time_s))
    return taken, missed


def _command_id(call: ServiceCall) -> int | None:
    """The command_id a traced command's reply gave, if it is one."""
    try:
        reply = msgspec.json.decode(bytes(call.reply))
    except (msgspec.DecodeError, RecursionError):
        return None
    command_id = reply.get("command_id") if isinstance(reply, dict) else None
    return command_id if isinstance(command_id, int) else None


def _reset_inputs(run: Run) -> list[Input]:
    """Each reset: the first state of a new epoch, put back as it was."""
    states = sorted(run.states, key=lambda s: s.seq)
    resets = []
    for before, state in itertools.pairwise(states):
        if state.epoch == before.epoch:
            continue
        scheduled = state.sim_time_s > before.sim_time_s + 1e-12  # it replaced a period's state
        request = sim.ResetRequest(
            q=state.position,
            qdot=state.velocity,
            at_sim_time_s=state.sim_time_s if scheduled else None,
        )
        resets.append(
            Input(state.seq, RESET, sim.RESET.key, request, before.sim_time_s, state.sim_time_s)
        )
    return resets


def _scene_inputs(run: Run) -> list[Input]:
    """Each change of the scene, given again whole at the state before the first that names it
    (it takes effect with the simulator's next state)."""
    states = sorted(run.states, key=lambda s: s.seq)
    firsts: dict[int, sim.JointState] = {}
    for before, state in itertools.pairwise(states):
        if state.scene != before.scene and state.scene not in firsts:
            firsts[state.scene] = before
    inputs = []
    for scene in run.scenes:
        last = firsts.get(scene.version)  # the state before the first in the scene
        if scene.version == 0 or last is None:
            continue
        change = SceneChange(obstacles=scene.obstacles)
        inputs.append(
            Input(last.seq + 1, SCENE, SCENE_CHANGE.key, change, last.sim_time_s, last.sim_time_s)
        )
    return inputs


def recorded_inputs(run: Run, period_s: float) -> tuple[list[Input], list[str]]:
    """Every input of a recorded run in the order it took effect; and what could not be placed."""
    commands, missed = _command_inputs(run, period_s)
    given = commands + _reset_inputs(run) + _scene_inputs(run)
    return sorted(given, key=lambda i: (i.seq, i.order)), missed


def recording(path: Path) -> Run:
    """A recording to re-run, or ValueError saying why it cannot be."""
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    run = load_run(path)
    if run.metadata.get("clock") is None:
        raise ValueError(f"{path} has no run metadata (velkin.run): its robot is not known")
    if not run.states:
        raise ValueError(f"{path} holds no joint states to re-run")
    if run.calls and not any(r.command_id for r in run.references):
        commands = [c for c in run.calls if f"{c.service}/{c.query}" in COMMANDS and not c.error]
        if commands:
            raise ValueError(
                f"{path} was recorded by a velkin whose references name no command_id: when "
                "its commands took effect is not known"
            )
    return run


def scene_file(run: Run, folder: Path) -> Path | None:
    """The scene the run started in (its version 0) as a scene file in `folder`, with each mesh
    copied beside it; None for a run that started without obstacles."""
    first = next((scene for scene in run.scenes if scene.version == 0), None)
    if first is None or not first.obstacles:
        return None
    scene = msgspec.json.decode(msgspec.json.encode(first), type=Scene)  # a copy
    folder.mkdir(parents=True, exist_ok=True)
    for index, obstacle in enumerate(scene.obstacles):
        if obstacle.mesh is not None:  # an absolute path where it was recorded: copied here
            copy = folder / f"mesh{index}_{Path(obstacle.mesh).name}"
            shutil.copyfile(obstacle.mesh, copy)
            obstacle.mesh = copy.name
    path = folder / "scene.json"
    path.write_bytes(msgspec.json.encode(scene))
    return path
