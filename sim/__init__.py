"""The simulated arm (`velkin sim`): pybullet physics (physics.py), the simulator's periods, clock
and watchdog (simulator.py), and the process that puts it on Zenoh (service.py).

May import velkin.robot, velkin.transport, velkin.schemas and velkin.process.
"""
