"""The arm's rigid-body model at one configuration, from Pinocchio: the controller's hot path.

Each control period asks for the tool's pose and Jacobian (twice: where the period starts and
halfway through it), the mass matrix, the inverse dynamics and gravity. Pinocchio computes each
in one to four microseconds from Python, where velkin's vectorised numpy (chain_kinematics.py,
made for the kinematics service's batches) spent about 100 us on one configuration and a pybullet
client (dynamics.py) 5 to 35 us a call. The tests check this model against those two, each an
independent implementation: pybullet's mass matrix and inverse dynamics, velkin's own chain
kinematics (tests/unit/robot/test_rigid_body.py).

The model is the URDF's, built by Pinocchio's own parser from the text velkin has already checked
(velkin.robot.urdf_checks), with every joint off the chain (a gripper's fingers, a mimic joint,
another branch) locked at its lock position (or 0), as pybullet's client holds them. Poses and
Jacobians are in the base link's frame ("world" here), the Jacobian's rows vx, vy, vz, wx, wy, wz
at the tool frame's origin, as chain_kinematics.py gives them. A continuous joint is two entries
(cos, sin) of Pinocchio's configuration: velkin's angles are mapped through each joint's idx_q.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence

import numpy as np
import pinocchio
from numpy.typing import NDArray

from velkin.process import Closable
from velkin.robot.model import GRAVITY_M_S2, RobotModel, load_robot

Array = NDArray[np.float64]
#: one value per chain joint: a list (a message's) or an array
Values = Sequence[float] | Array


class RigidBody(Closable):
    """Tool pose and Jacobian, mass matrix, inverse dynamics and gravity of a model's chain at one
    configuration (N,), N the chain's joints in order (RobotModel.joint_names). Each thread has a
    Pinocchio Data of its own (the loop's, a queryable's checking gains), so none waits."""

    def __init__(self, model: RobotModel | None = None) -> None:
        self.model = model or load_robot()
        self.pin_model = _chain_model(self.model)
        self._local = threading.local()
        self.tool_frame = self._frame(self.model.tool_link)
        joints = [self.pin_model.joints[self._joint(name)] for name in self.model.joint_names]
        self._idx_v = np.array([joint.idx_v for joint in joints])
        identity = list(range(len(joints)))
        #: velocities in the chain's order, one entry a joint: they pass through as they are
        self._plain = self._idx_v.tolist() == identity and self.pin_model.nv == len(joints)
        #: positions too (no continuous joint)
        self._plain_q = self._plain and all(joint.nq == 1 for joint in joints)
        #: each joint's first entry in Pinocchio's configuration, and whether it is an angle on
        #: the circle (a continuous joint: cos, sin)
        self._entries = [(joint.idx_q, joint.nq == 2) for joint in joints]
        #: where crba fills M (its upper triangle, the diagonal with it)
        self._upper = np.triu(np.ones((self.pin_model.nv, self.pin_model.nv), dtype=bool))
        # the base link's placement in Pinocchio's world (the URDF's root): fixed, since no chain
        # joint lies between them
        data = self.data
        pinocchio.framesForwardKinematics(self.pin_model, data, pinocchio.neutral(self.pin_model))
        world_from_base = data.oMf[self._frame(self.model.base_link)]
        self._base_is_root = bool(world_from_base.isIdentity())
        self._base_from_world = world_from_base.inverse()
        self._base_rotation = self._base_from_world.rotation.copy()

    @property
    def data(self) -> pinocchio.Data:
        """This thread's Pinocchio Data (made at its first call)."""
        try:
            return self._local.data
        except AttributeError:
            data = self._local.data = self.pin_model.createData()
            return data

    def _at(self, q: Values) -> _At:
        """This thread's last configuration, if it is q, else q's (a period asks at the state's q
        for the gravity, the mass matrix and the joint inertias, the PID's the gravity twice)."""
        at: _At | None = getattr(self._local, "at", None)
        values = q.tolist() if isinstance(q, np.ndarray) else q if isinstance(q, list) else list(q)
        if at is None or at.values != values:  # a list's, or an array's: compared by value
            values = [float(v) for v in values]  # a copy: q may change after
            at = self._local.at = _At(values, self._configuration_of(values))
        return at

    def _frame(self, link: str) -> int:
        if not self.pin_model.existFrame(link):  # velkin's parser took what Pinocchio's did not
            raise ValueError(f"Pinocchio's model of {self.model.name!r} has no link {link!r}")
        return int(self.pin_model.getFrameId(link))

    def _joint(self, name: str) -> int:
        if not self.pin_model.existJointName(name):
            raise ValueError(f"Pinocchio's model of {self.model.name!r} has no joint {name!r}")
        return int(self.pin_model.getJointId(name))

    def configuration(self, q: Values) -> Array:
        """Pinocchio's configuration vector of velkin's joint values q (N,)."""
        if self._plain_q and isinstance(q, np.ndarray):  # an array passes through as it is
            return np.asarray(q, dtype=np.float64)
        return self._at(q).q  # a list is converted once per configuration

    def _configuration_of(self, values: list[float]) -> Array:
        if self._plain_q:
            return np.array(values, dtype=np.float64)
        entries = [0.0] * self.pin_model.nq
        for (index, circle), value in zip(self._entries, values, strict=True):
            if circle:
                entries[index], entries[index + 1] = math.cos(value), math.sin(value)
            else:
                entries[index] = value
        return np.array(entries)

    def _tangent(self, values: Values) -> Array:
        """Pinocchio's velocity (or acceleration) vector of velkin's (N,)."""
        array = np.asarray(values, dtype=np.float64)
        if self._plain:
            return array
        result = np.zeros(self.pin_model.nv)
        result[self._idx_v] = array
        return result

    def chain_columns(self, matrix: Array) -> Array:
        """The columns of a matrix over Pinocchio's velocity (a joint's Jacobian, M x nv) in
        the chain's order (M x N)."""
        return matrix if self._plain else matrix[:, self._idx_v]

    def pose_and_jacobian(self, q: Values) -> tuple[Array, Array]:
        """world_from_tool (4, 4) and the geometric Jacobian (6, N) at q."""
        jacobian = self.jacobian(q)
        return self._tool_in_base(), jacobian

    def jacobian(self, q: Values) -> Array:
        """The geometric Jacobian (6, N) at q."""
        model, data, frame = self.pin_model, self.data, self.tool_frame
        pinocchio.computeJointJacobians(model, data, self.configuration(q))
        jacobian: Array = pinocchio.getFrameJacobian(
            model, data, frame, pinocchio.LOCAL_WORLD_ALIGNED
        )
        if not self._plain:
            jacobian = jacobian[:, self._idx_v]
        if self._base_is_root:
            return jacobian
        rotation = self._base_rotation
        return np.vstack((rotation @ jacobian[:3], rotation @ jacobian[3:]))

    def tool_pose(self, q: Values) -> Array:
        """world_from_tool (4, 4) at q."""
        pinocchio.forwardKinematics(self.pin_model, self.data, self.configuration(q))
        return self._tool_in_base()

    def _tool_in_base(self) -> Array:
        """The tool frame's placement in the base link's frame (4, 4), from the joint placements
        this thread's Data holds."""
        placement = pinocchio.updateFramePlacement(self.pin_model, self.data, self.tool_frame)
        pose: Array = (
            placement if self._base_is_root else self._base_from_world * placement
        ).homogeneous
        return pose

    def mass_matrix(self, q: Values) -> Array:
        """M(q) of the chain's joints (N, N)."""
        at = self._at(q)
        if at.mass is None:
            upper = pinocchio.crba(self.pin_model, self.data, at.q)  # its upper triangle
            matrix: Array = np.where(self._upper, upper, upper.T)
            at.mass = matrix if self._plain else matrix[np.ix_(self._idx_v, self._idx_v)]
        return at.mass.copy()

    def joint_inertias(self, q: Values) -> Array:
        """Each joint's inertia with the other joints free, 1 / (M(q)^-1)_jj (kg m^2 or kg):
        Pinocchio's M^-1 (its ABA), where numpy's inverse of M cost ten times as much."""
        at = self._at(q)
        if at.inertias is None:
            diagonal = pinocchio.computeMinverse(self.pin_model, self.data, at.q).diagonal()
            at.inertias = 1.0 / (diagonal if self._plain else diagonal[self._idx_v])
        return at.inertias.copy()

    def inverse_dynamics(self, q: Values, qdot: Values, qddot: Values) -> Array:
        """M(q) qddot + C(q, qdot) qdot + g(q): the joint efforts that give qddot at (q, qdot)
        (the joints' damping apart)."""
        efforts: Array = pinocchio.rnea(
            self.pin_model,
            self.data,
            self.configuration(q),
            self._tangent(qdot),
            self._tangent(qddot),
        )
        return efforts.copy() if self._plain else efforts[self._idx_v]  # rnea returns its tau

    def gravity(self, q: Values) -> Array:
        """The efforts that hold the arm still at q, g(q)."""
        at = self._at(q)
        if at.gravity is None:
            efforts = pinocchio.computeGeneralizedGravity(self.pin_model, self.data, at.q)
            at.gravity = efforts.copy() if self._plain else efforts[self._idx_v]
        return at.gravity.copy()

    def close(self) -> None:
        """Nothing to release (a context manager, as the pybullet model it replaced)."""


class _At:
    """One configuration, and what has been computed at it (on one thread)."""

    __slots__ = ("gravity", "inertias", "mass", "q", "values")

    def __init__(self, values: list[float], q: Array) -> None:
        self.values, self.q = values, q  # velkin's joint values; Pinocchio's configuration
        self.gravity: Array | None = None
        self.mass: Array | None = None
        self.inertias: Array | None = None


def _chain_model(model: RobotModel) -> pinocchio.Model:
    """Pinocchio's model of the URDF, every joint but the chain's locked where it is held."""
    full = full_model(model.urdf_text, model.name)
    to_lock, configuration = chain_locks(full, model)
    if not to_lock:
        return full
    return pinocchio.buildReducedModel(full, to_lock, configuration)


def full_model(urdf_text: str, name: str) -> pinocchio.Model:
    """Pinocchio's model of a URDF's whole tree, under velkin's gravity (a one-line ValueError
    where its parser refuses what velkin's took)."""
    try:
        full = pinocchio.buildModelFromXML(urdf_text)
    except (RuntimeError, ValueError) as error:
        first = str(error).strip().splitlines()[-1] if str(error).strip() else type(error).__name__
        raise ValueError(f"Pinocchio cannot load {name!r}'s URDF: {first}") from None
    full.gravity.linear = np.array([0.0, 0.0, -GRAVITY_M_S2])
    return full


def chain_locks(full: pinocchio.Model, model: RobotModel) -> tuple[list[int], Array]:
    """The joints of the whole tree off the chain (Pinocchio's ids), and a configuration that
    holds each at its lock position (or 0): what buildReducedModel takes."""
    chain = set(model.joint_names)
    locked = model.locked_positions
    configuration = pinocchio.neutral(full)
    to_lock: list[int] = []
    for joint_id in range(1, full.njoints):
        name = full.names[joint_id]
        if name in chain:
            continue
        to_lock.append(joint_id)
        joint = full.joints[joint_id]
        position = locked.get(name, 0.0)
        if joint.nq == 1:
            configuration[joint.idx_q] = position
        elif joint.nq == 2:  # continuous
            configuration[joint.idx_q : joint.idx_q + 2] = (np.cos(position), np.sin(position))
    return to_lock, configuration
