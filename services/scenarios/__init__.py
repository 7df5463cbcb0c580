"""What runs on a stack and how it is measured: the scenarios, their figures, the demo, resim.

- `scenario.py`: `velkin scenario [NAME]`, a scenario on a running stack and its figures
- `task3_scenario.py`: the original's Task 3 (rrbot), a tool velocity until the arm is at rest
- `task3_figures.py`: Task 3's figures from the messages of a run (a pure function)
- `arm_scenario.py`: the arm scenario (any arm), tool twists in turn from home
- `arm_figures.py`: the arm scenario's figures from the messages of a run (a pure function)
- `part1_kinematics.py`: the original's Part 1, forward and inverse kinematics checked
- `part2_joint_steps.py`: the original's Part 2, a joint-position step per joint, its CSV and plot
- `step_response.py`: `velkin scenario step`, the tuning bench (one joint's step, its PID terms)
- `demo.py`: `velkin demo`, a scenario end to end on a stack of its own, recorded and plotted
- `resim.py`: `velkin resim`, a recording's inputs run again and the runs compared
- `collect.py`: every joint state and reference a run publishes, collected while it runs
- `sim_clock.py`: how a script gets to a simulation time, the same way in every run
- `stack_watch.py`: whether a scenario's stack stayed the same stack while it ran
- `tables.py`: figures as text, a column a run
- `local_loop.py`: the control loop in one process without Zenoh (benchmarks, tests)

The top of the layering with velkin.stack, which it uses to start stacks (velkin.stack never
imports it): it may import any role; only the CLI imports it.
"""
