"""velkin: velocity-level kinematics and control of any serial arm from its URDF, over Eclipse
Zenoh: separate processes (simulator, kinematics service, controller, recorder) exchange joint
states and commands; every run is recorded to MCAP and seen in Rerun, Foxglove or ROS 2.

One sub-package per role, each importing only the roles below it
(tests/unit/project/test_layout.py):
- robot/: the robot as its URDF describes it, its kinematics and dynamics (a pure library).
- transport/: Zenoh for every process: the flags, the session, queryables and streams.
- kinematics/: the kinematics service (`velkin kinematics`).
- controller/: the controller (`velkin controller`).
- recording/: MCAP recordings: the recorder, replay, export and comparison.
- viewing/: looking at runs: Rerun, the PNG plots, and the live Foxglove face.
- ros2/: the ROS 2 face over rmw_zenoh (`velkin ros2`).
- stack/: running whole stacks: the router, `velkin up` and its supervision, `down`, `ps`.
- scenarios/: what runs on a stack and how it is measured: Task 3, the parts, the demo, resim.
- clients/: a user's clients of a running stack: `velkin call`, `velkin teleop`.
- cli.py: the `velkin` command, a subcommand per process and per client action.
- process.py: what every process does alike: logging, signals, exit codes, its parent.
- scheduling.py: how a process takes the CPU: niced observers, SCHED_FIFO for the loop.

Installed under velkin too, from folders of their own: velkin.schemas (schemas/, the wire
contract) and velkin.sim (sim/, the simulated arm).
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # to mypy a plain attribute: a module __getattr__ would type any name as str
    __version__: str
else:

    def __getattr__(name: str) -> str:
        """`velkin.__version__`, read from the installed package's metadata when first asked for:
        importlib.metadata costs every process 30-40 ms to import, and most never ask."""
        if name != "__version__":
            raise AttributeError(f"module 'velkin' has no attribute {name!r}")
        from importlib.metadata import PackageNotFoundError, version

        try:
            found = version("velkin")
        except PackageNotFoundError:  # running from a source tree that was never installed
            found = "0+unknown"
        globals()["__version__"] = found
        return found
