"""The robot as its URDF describes it: the model, its kinematics and its dynamics, and the URDFs.

Pure library: it imports nothing else of velkin (no Zenoh, no schemas), so that every process,
tool and test can use it.

- catalog.py: choosing the robot (`PATH|NAME`: rrbot, panda, iiwa, xarm6), rrbot's home.
- selection.py: the flags that choose it (`--robot`, `--base`, `--tool`, mesh folders).
- urdf_checks.py: what a URDF may hold, checked before anything uses a value.
- meshes.py: where a URDF's meshes are, and only inside the folders they may be read from.
- joint.py: one URDF joint (Joint, JointType).
- chain.py: the serial chain, base to tool, picked out of the URDF's tree; locked joints.
- model.py: the robot model (RobotModel) parsed from a URDF, and load_robot.
- tree_poses.py: every joint of the tree as a transform, for /tf.
- home.py: the home configuration chosen from any URDF.
- chain_kinematics.py: forward kinematics and the Jacobian of any chain, vectorised over batches.
- rigid_body.py: the chain's pose, Jacobian and dynamics at one configuration (Pinocchio): the
  controller's hot path.
- inverse_position.py: numerical inverse position kinematics of any chain.
- kinematics.py: rrbot's closed form, forward and inverse.
- scara_floats.py: rrbot's closed-form velocity kinematics at one configuration, on floats.
- elementwise.py: the closed form's maths, for one configuration or a batch.
- diffik.py: differential inverse kinematics, one period at a time (a QP).
- svd.py: the singular value decomposition the period takes, without numpy's wrapper.
- joint_bounds.py: how fast each joint may move over the next period.
- collision.py: the arm's collision geometry, the obstacles, and each period's distance constraints.
- collision_shapes.py: the shapes collisions are measured between: the arm's and the obstacles'.
- collision_pairs.py: which link pairs are checked (as MoveIt's setup assistant, and an SRDF).
- collision_reach.py: how far the geometry may have moved, how fast a pair may close (bounds).
- clearance.py: a joint velocity made to keep every distance constraint (a QP).
- dynamics.py: pybullet's client of the URDF (the simulator's) and its dynamics (the tests' check).
"""
