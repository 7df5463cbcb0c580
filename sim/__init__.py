"""The simulated arm (`velkin sim`).

May import velkin.robot, velkin.transport, velkin.schemas and velkin.process.

- service.py: the process that puts the simulator on Zenoh.
- simulator.py: the simulator without the network: periods, clock, watchdog.
- physics.py: pybullet, headless, the URDF loaded for torque control.
- scene.py: a scene's obstacles as fixed bodies in the physics, and the contacts counted.
- drive.py: the joint drives' law, applied at every physics step.
- config.py: how the simulator runs, each default stated once.
- pacing.py: lockstep's speed cap (`--max-rtf`).
- reset_check.py: what a reset may ask for.
- robot_info.py: what the simulator says about its robot.
"""
