"""The robot as its URDF describes it: the model, its kinematics and its dynamics, and the URDFs.

Pure library: it imports nothing else of velkin (no Zenoh, no schemas), so that every process,
tool and test can use it.
"""
