"""Looking at runs: Rerun, the PNG plots, and Foxglove live.

May import velkin.recording (to read runs), velkin.robot, velkin.transport, velkin.schemas and
velkin.process.

- viewer.py: `velkin view`: a run to Rerun, live over Zenoh or from a recording.
- rerun_log.py: what a run looks like on a Rerun timeline.
- rerun_sinks.py: where a Rerun view goes (the viewer's config), and the stream that sends it.
- scene_view.py: a scene's obstacles in the Rerun view.
- arm.py: the arm in Rerun: its URDF's geometry moved by the joint states.
- blueprint.py: the Rerun layout, for an arm of any number of joints.
- recorded.py: which arm a recording or a message is of.
- plot.py: `velkin plot`: PNG figures of a recorded run.
- plot_style.py: how a panel of the PNG figures is drawn.
- colours.py: the series' colours, for the PNG figures and Rerun.
- foxglove_live.py: `velkin foxglove`: a Foxglove WebSocket server on a running stack.
- foxglove_feeds.py: the channels it shows, and /tf, /robot_description, /commanded_twist.
- foxglove_services.py: velkin's queryables as Foxglove services, gains as parameters.
- origin_gate.py: the server's front door, refusing web origins not allowed.
- foxglove_layout.py: `velkin foxglove-layout`: a Foxglove layout for a run.
"""
