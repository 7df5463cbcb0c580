"""The controller (`velkin controller`): one control period at a time, for a law a profile names.

Network-free (a test runs them without Zenoh):
- period.py: CoreBase, what every law's period shares, and the questions a law answers.
- pid.py: the PID law's period (PidCore), for the arm its profiles were tuned for (rrbot).
- pid_law.py: the PID's maths: PID on velocity error, feed-forward from the URDF.
- computed_torque.py: the computed-torque law's period (ComputedTorqueCore), for any arm.
- torque_effort.py: the computed-torque law's effort toward its reference (TorqueEffort).
- laws.py: the core a profile's law asks for (the factory), its acceleration and jerk limits.
- gains.py: the gains every law is tuned by, and the per-joint vectors.
- gain_bounds.py: the bounds that keep each law's gains stable on a robot.
- reference_limits.py: what keeps the PID's reference safe (singularity, limits, effort budget).
- jerk_limits.py: every law's jerk-limited ramp toward its target (JerkLimiter, ruckig).
- keep_clear.py: what keeps every law's reference clear of the arm itself and the scene.
- scene_follow.py: the scene each joint state is in, put into the law's distances.
- profiles.py: the profiles (velkin's, the original's, computed torque) and the run config.
- command.py: the command in force, and the runs of the arm it is for.
- schedule.py: the commands submitted for a later control update.
- counters.py: the loop's counters (updates, failures, compute times).
- drive.py: a law's effort as a drive command (setpoints and gains for the joint drives).
- tool_tracking.py: where the tool should be (PoseTarget), and frame rotations.
- tool_line.py: the PID's straight line in the tool mode.
- tool_goal.py: a tool pose goal: the straight line to it, then holding it.
- tool_stream.py: the tool's commanded and measured motion, for the viewers.
- replies.py: the gains and status replies.
On Zenoh:
- handlers.py: the queryables (commands, gains, status), for any law.
- loop.py: joint states in, drive commands or efforts out.
- service.py: the process.
May import velkin.robot, velkin.transport, velkin.schemas and velkin.process.
"""
