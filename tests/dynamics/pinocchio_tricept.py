"""An independent multibody model of a Tricept in Pinocchio, to check the generated dynamics kernels.

The model is the contract of docs/dynamics.md built from joints and bodies, with the three
kinematic loops closed by the engine's constraints instead of by the project's kinematics:

* the radial link's *tube*: a Cardan (universal) joint at O_0 whose rotation is
  R = R_y(alpha) R_x(-beta) (derive.model's R), carrying the tube's inertia (com R c_t from O_0);
* the *moving body* (platform, rod, a wrist housing that does not turn): a prismatic joint along
  the tube's z axis, so its frame is frame 3, T_3 = [R, p] with p = r R e_z;
* per leg i a *cylinder* on a Cardan joint at a_i (rotation R_y(gamma_i) R_x(delta_i), the leg along
  the rotated z axis) and a *piston* on a prismatic joint along the leg, whose origin is the leg's
  end; the cylinder's com at a_i + e_c u_i, the piston's at B_i - e_p u_i, each with the transverse
  inertia of the file and zero axial inertia (so the spin about the leg, which the Cardan joint
  ties to the leg's direction and the contract neglects, carries no energy: the same kinetic energy
  as the contract's angular velocity u_i x u_i_dot);
* *wrist body j* on a revolute joint about the line (c_j, w_j) of [wrist] (frame 3 at zero angles),
  child of body j - 1 (the moving body for j = 1): its pose is T_3 E_1 ... E_j as in derive.machine;
  the tool belongs to the last body (a frame ``tool`` marks the tool frame);
* per leg one 3-D point constraint (Pinocchio's RigidConstraintModel CONTACT_3D between two joints)
  that holds the piston's end on the platform point B_i = p + R b_i.

Actuation: f_i on leg i's prismatic joint (positive extending), tau_j on wrist joint j; gravity of
[dynamics] gravity in frame 0.  Friction is not modelled (compare with friction off).

A state s, s_dot becomes a configuration and a velocity of the 12 + n joints: the tube's angles and
length from p (derive.geometry.x_of_p), each leg's Cardan angles and length from B_i - a_i, the wrist
angles as they are; the velocity solves the square system "each piston's end moves with B_i, O_3
moves with p_dot, the wrist joints turn at theta_dot".  ``forward_dynamics`` runs Pinocchio's
constraint dynamics (constraintDynamics, the exact KKT solve: proximal mu = 0) and reads back the
classical acceleration of O_3 in frame 0 and the wrist joints' accelerations; ``inverse_dynamics``
takes the joints' accelerations from the same rows at acceleration level, RNEA's joint efforts, and
splits them into the actuators' efforts and the loops' reactions (a square solve).

Units: Pinocchio works in SI (m, kg, s); the functions of this module take and return the project's
units: s = (p in mm, theta in rad), s_dot in mm/s and rad/s, s_ddot in mm/s^2 and rad/s^2, tau in N
(legs) and N m (wrist).  The `[dynamics]` table is read here with tomllib (the format of
docs/dynamics.md); the kinematic part through derive.geometry.
"""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from derive import geometry

MM = 1e-3  # m per mm
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
_E_X, _E_Y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])


# --- the [dynamics] table ----------------------------------------------------------------------


@dataclass(frozen=True)
class RigidBody:
    """Mass (kg), com (m; a 3-vector in the body's reference frame) and inertia about the com
    (kg m^2, 3 x 3, that frame's axes)."""

    mass: float
    com: tuple
    inertia: tuple

    def pinocchio(self, offset=(0.0, 0.0, 0.0)) -> pin.Inertia:
        """The body's inertia in a joint frame whose origin is at ``offset`` (m) in the body's
        reference frame, with the same axes."""
        lever = np.array(self.com, dtype=float) - np.array(offset, dtype=float)
        return pin.Inertia(float(self.mass), lever, np.array(self.inertia, dtype=float))


@dataclass(frozen=True)
class LegBody:
    """A leg's cylinder or piston: mass (kg), com distance along the leg (m), transverse inertia
    about the com (kg m^2)."""

    mass: float
    com: float
    inertia: float


@dataclass(frozen=True)
class Dynamics:
    gravity: tuple  # m/s^2, frame 0
    moving: RigidBody  # frame 3
    tube: RigidBody  # com from O_0 in frame 3 axes
    cylinder: LegBody  # com from a_i along the leg
    piston: LegBody  # com from B_i back along the leg
    wrist: tuple  # RigidBody per wrist axis, frame 3 at zero angles


def _rigid(table: dict, key: str) -> RigidBody:
    try:
        com = tuple(float(c) * MM for c in table["com"])
        inertia = tuple(tuple(float(v) for v in row) for row in table["inertia"])
        body = RigidBody(float(table["mass"]), com, inertia)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"dynamics.{key}: {exc!r}") from None
    if len(com) != 3 or len(inertia) != 3 or any(len(row) != 3 for row in inertia):
        raise ValueError(f"dynamics.{key}: com must be 3 numbers and inertia 3 x 3")
    return body


def _leg(table: dict, key: str) -> LegBody:
    try:
        return LegBody(float(table["mass"]), float(table["com"]) * MM, float(table["inertia"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"dynamics.{key}: {exc!r}") from None


def dynamics_of(table: dict) -> Dynamics:
    """The [dynamics] table (as tomllib reads it) in SI units."""
    gravity = tuple(float(g) for g in table.get("gravity", DEFAULT_GRAVITY))
    if len(gravity) != 3:
        raise ValueError("dynamics.gravity: must be 3 numbers")
    wrist = tuple(_rigid(w, f"wrist[{j}]") for j, w in enumerate(table.get("wrist", [])))
    return Dynamics(
        gravity,
        _rigid(table["moving"], "moving"),
        _rigid(table["tube"], "tube"),
        _leg(table["cylinder"], "cylinder"),
        _leg(table["piston"], "piston"),
        wrist,
    )


def load(path) -> tuple[geometry.Geometry, Dynamics]:
    """(the geometry's kinematic part by the project's loader, its [dynamics] table in SI)."""
    path = Path(path)
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    if "dynamics" not in data:
        raise ValueError(f"{path}: no [dynamics] table")
    table = data.pop("dynamics")
    geo = geometry.from_dict(data, str(path))
    dyn = dynamics_of(table)
    n = len(geo.wrist or ())
    if len(dyn.wrist) != n:
        raise ValueError(f"{path}: {len(dyn.wrist)} [[dynamics.wrist]] bodies for {n} wrist axes")
    return geo, dyn


# --- the model ---------------------------------------------------------------------------------


def _translation(t) -> pin.SE3:
    return pin.SE3(np.eye(3), np.array(t, dtype=float))


def _leg_inertia(body: LegBody, along: float) -> pin.Inertia:
    """A leg body with its com at ``along`` (m) on the joint frame's z axis, transverse inertia."""
    return pin.Inertia(body.mass, np.array([0.0, 0.0, along]), np.diag([body.inertia, body.inertia, 0.0]))


class TriceptEngine:
    """The Pinocchio model of one geometry, and the maps between the project's state and the
    engine's configuration.  ``forward_dynamics`` runs Pinocchio's constraint dynamics."""

    def __init__(self, geo: geometry.Geometry, dyn: Dynamics):
        self.geo, self.dyn = geo, dyn
        self.n = len(geo.wrist or ())
        self.dof = 3 + self.n
        self.a = [np.array(a) * MM for a in geo.base_points]
        self.b = [np.array(b) * MM for b in geo.platform_points]
        m = pin.Model()
        m.gravity = pin.Motion(np.array(dyn.gravity, dtype=float), np.zeros(3))
        # the radial link: R = R_y(alpha) R_x(-beta) = R_y(q0) R_(-x)(q1), q = (alpha, beta)
        self.tube = m.addJoint(0, pin.JointModelUniversal(_E_Y, -_E_X), pin.SE3.Identity(), "tube")
        m.appendBodyToJoint(self.tube, dyn.tube.pinocchio(), pin.SE3.Identity())
        self.rod = m.addJoint(self.tube, pin.JointModelPZ(), pin.SE3.Identity(), "rod")
        m.appendBodyToJoint(self.rod, dyn.moving.pinocchio(), pin.SE3.Identity())
        self.platform_frame = m.addFrame(pin.Frame("O3", self.rod, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
        # the wrist, before the legs: Pinocchio's CRBA takes each subtree's joints as numbered
        # consecutively, depth first (a wrist added after the legs gives a wrong mass matrix, and
        # test_dynamics_engine checks it).  Joint frame j = T_3 E_1 .. E_j Trans(c_j), so its placement
        # in joint j - 1's frame is Trans(c_j - c_(j-1)) (c_0 = O_3), the rotation about w_j (frame 3 axes)
        self.wrist = []
        parent, previous = self.rod, np.zeros(3)
        for axis, body in zip(geo.wrist or (), dyn.wrist):
            c = np.array(axis.point) * MM
            jid = m.addJoint(
                parent,
                pin.JointModelRevoluteUnaligned(np.array(axis.unit)),
                _translation(c - previous),
                f"wrist{len(self.wrist) + 1}",
            )
            m.appendBodyToJoint(jid, body.pinocchio(offset=c), pin.SE3.Identity())
            self.wrist.append(jid)
            parent, previous = jid, c
        self.tool_frame = None
        if geo.tool is not None:
            tool = pin.SE3(np.array(geo.tool.rotation), np.array(geo.tool.position) * MM - previous)
            self.tool_frame = m.addFrame(pin.Frame("tool", parent, tool, pin.FrameType.OP_FRAME))
        self.cylinders, self.pistons, self.anchor_frames, self.tip_frames = [], [], [], []
        for i in range(3):
            cyl = m.addJoint(0, pin.JointModelUniversal(_E_Y, _E_X), _translation(self.a[i]), f"cylinder{i + 1}")
            m.appendBodyToJoint(cyl, _leg_inertia(dyn.cylinder, dyn.cylinder.com), pin.SE3.Identity())
            pis = m.addJoint(cyl, pin.JointModelPZ(), pin.SE3.Identity(), f"piston{i + 1}")
            m.appendBodyToJoint(pis, _leg_inertia(dyn.piston, -dyn.piston.com), pin.SE3.Identity())
            self.cylinders.append(cyl)
            self.pistons.append(pis)
            self.tip_frames.append(
                m.addFrame(pin.Frame(f"tip{i + 1}", pis, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
            )
            self.anchor_frames.append(
                m.addFrame(pin.Frame(f"B{i + 1}", self.rod, _translation(self.b[i]), pin.FrameType.OP_FRAME))
            )
        self.model = m
        self.data = m.createData()
        self.constraints = pin.StdVec_RigidConstraintModel()
        for i in range(3):
            self.constraints.append(
                pin.RigidConstraintModel(
                    pin.ContactType.CONTACT_3D,
                    m,
                    self.pistons[i],
                    pin.SE3.Identity(),
                    self.rod,
                    _translation(self.b[i]),
                    pin.LOCAL,
                )
            )
        self.constraint_data = pin.StdVec_RigidConstraintData()
        for c in self.constraints:
            self.constraint_data.append(c.createData())
        pin.initConstraintDynamics(m, self.data, self.constraints, self.constraint_data)
        self.prox = pin.ProximalSettings(1e-14, 0.0, 1)  # mu = 0, one step: the exact KKT solve
        iq, iv = m.idx_qs, m.idx_vs
        self.leg_v = [iv[j] for j in self.pistons]
        self.wrist_v = [iv[j] for j in self.wrist]
        self._iq, self._iv = iq, iv

    # -- state <-> configuration --

    def configuration(self, s) -> np.ndarray:
        """The engine's q for the project's state s (p in mm, theta in rad): every loop closed."""
        s = np.asarray(s, dtype=float)
        p = s[:3] * MM
        r, al, be = geometry.x_of_p(p)
        R = geometry.rotation([r, al, be])
        q = np.zeros(self.model.nq)
        iq = self._iq
        q[iq[self.tube] : iq[self.tube] + 2] = (al, be)
        q[iq[self.rod]] = r
        for i in range(3):
            d = p + R @ self.b[i] - self.a[i]
            length = float(np.linalg.norm(d))
            u = d / length
            # u = R_y(gamma) R_x(delta) e_z = (sin(gamma) cos(delta), -sin(delta), cos(gamma) cos(delta))
            q[iq[self.cylinders[i]] : iq[self.cylinders[i]] + 2] = (
                math.atan2(u[0], u[2]),
                math.atan2(-u[1], math.hypot(u[0], u[2])),
            )
            q[iq[self.pistons[i]]] = length
        for j, jid in enumerate(self.wrist):
            q[iq[jid]] = s[3 + j]
        return q

    def _kinematics(self, q, v=None, a=None):
        m, d = self.model, self.data
        v = np.zeros(m.nv) if v is None else v
        a = np.zeros(m.nv) if a is None else a
        pin.forwardKinematics(m, d, q, v, a)
        pin.updateFramePlacements(m, d)
        pin.computeJointJacobians(m, d, q)

    def _frame_jacobian(self, frame) -> np.ndarray:
        return pin.getFrameJacobian(self.model, self.data, frame, pin.LOCAL_WORLD_ALIGNED)[:3]

    def _classical(self, frame) -> np.ndarray:
        return pin.getFrameClassicalAcceleration(self.model, self.data, frame, pin.LOCAL_WORLD_ALIGNED).linear

    def loop_rows(self) -> np.ndarray:
        """(9, nv): the velocity of each piston's end minus that of B_i, frame 0 (after
        ``_kinematics``)."""
        return np.vstack(
            [self._frame_jacobian(t) - self._frame_jacobian(b) for t, b in zip(self.tip_frames, self.anchor_frames)]
        )

    def _state_rows(self) -> np.ndarray:
        """(nv, nv): the loop rows, then p_dot's and theta_dot's rows (after ``_kinematics``)."""
        select = np.zeros((self.n, self.model.nv))
        for j, k in enumerate(self.wrist_v):
            select[j, k] = 1.0
        return np.vstack([self.loop_rows(), self._frame_jacobian(self.platform_frame), select])

    def velocity(self, q, s_dot) -> np.ndarray:
        """The engine's v (SI) for the state's rates: the loops' rows give zero, p_dot and theta_dot."""
        s_dot = np.asarray(s_dot, dtype=float)
        self._kinematics(q)
        rhs = np.concatenate([np.zeros(9), s_dot[:3] * MM, s_dot[3:]])
        return np.linalg.solve(self._state_rows(), rhs)

    def state(self, q, v, a=None):
        """(s, s_dot, s_ddot or None) in the project's units from the engine's q, v (and a)."""
        self._kinematics(q, v, a)
        p = self.data.oMf[self.platform_frame].translation / MM
        p_dot = pin.getFrameVelocity(self.model, self.data, self.platform_frame, pin.LOCAL_WORLD_ALIGNED).linear / MM
        theta = [q[self._iq[j]] for j in self.wrist]
        theta_dot = [v[k] for k in self.wrist_v]
        s = np.concatenate([p, theta])
        s_dot = np.concatenate([p_dot, theta_dot])
        if a is None:
            return s, s_dot, None
        p_ddot = self._classical(self.platform_frame) / MM
        return s, s_dot, np.concatenate([p_ddot, [a[k] for k in self.wrist_v]])

    def loop_residual(self, q, v=None, a=None) -> tuple[float, float, float]:
        """The largest gap (m), relative velocity (m/s) and relative classical acceleration (m/s^2)
        between a piston's end and its platform point B_i."""
        self._kinematics(q, v, a)
        gap = max(
            np.linalg.norm(self.data.oMf[t].translation - self.data.oMf[b].translation)
            for t, b in zip(self.tip_frames, self.anchor_frames)
        )
        vel = 0.0 if v is None else float(np.max(np.abs(self.loop_rows() @ v)))
        acc = (
            0.0
            if a is None
            else max(
                np.linalg.norm(self._classical(t) - self._classical(b))
                for t, b in zip(self.tip_frames, self.anchor_frames)
            )
        )
        return float(gap), vel, float(acc)

    def generalized_forces(self, tau) -> np.ndarray:
        """The engine's joint efforts: f_i on the legs' prismatic joints, tau_j on the wrist joints."""
        tau = np.asarray(tau, dtype=float)
        full = np.zeros(self.model.nv)
        for k, t in zip(self.leg_v + self.wrist_v, tau):
            full[k] = t
        return full

    # -- dynamics in the engine's coordinates --

    def joint_accelerations(self, q, v, tau) -> np.ndarray:
        """Pinocchio's constraint dynamics: the joints' accelerations (SI).  Its factorisation needs
        a positive-definite joint-space mass matrix: with a massless body (a leg, the tube) it gives
        NaN, refused here (``inverse_dynamics`` inverts no mass matrix and takes massless bodies)."""
        a = pin.constraintDynamics(
            self.model, self.data, q, v, self.generalized_forces(tau), self.constraints, self.constraint_data, self.prox
        )
        if not np.all(np.isfinite(a)):
            raise ValueError(
                "Pinocchio's constraint dynamics gave a non-finite acceleration: a massless body "
                "makes the joint-space mass matrix singular"
            )
        return a

    def energy(self, q, v) -> float:
        """Kinetic plus potential energy (J), the potential zero at O_0."""
        kinetic = pin.computeKineticEnergy(self.model, self.data, q, v)
        return float(kinetic + pin.computePotentialEnergy(self.model, self.data, q))

    # -- the project's interface --

    def forward_dynamics(self, s, s_dot, tau) -> np.ndarray:
        """s_ddot (mm/s^2, rad/s^2) for the state and the efforts tau (N, N m)."""
        q = self.configuration(s)
        v = self.velocity(q, s_dot)
        a = self.joint_accelerations(q, v, tau)
        return self.state(q, v, a)[2]

    def inverse_dynamics(self, s, s_dot, s_ddot) -> np.ndarray:
        """tau (N, N m) that gives s_ddot: the joints' accelerations from the loops' and the state's
        rows, RNEA's joint efforts, and those efforts split into the actuators' and the loops'
        reaction forces (a square solve; no mass matrix is inverted, so massless bodies are fine)."""
        s_ddot = np.asarray(s_ddot, dtype=float)
        q = self.configuration(s)
        v = self.velocity(q, s_dot)
        self._kinematics(q, v)  # a = 0: the rows' drift terms
        rows = self._state_rows()
        drift = np.concatenate(
            [
                np.concatenate(
                    [self._classical(t) - self._classical(b) for t, b in zip(self.tip_frames, self.anchor_frames)]
                ),
                self._classical(self.platform_frame),
                np.zeros(self.n),
            ]
        )
        target = np.concatenate([np.zeros(9), s_ddot[:3] * MM, s_ddot[3:]])
        a = np.linalg.solve(rows, target - drift)
        effort = pin.rnea(self.model, self.data, q, v, a)
        self._kinematics(q)
        actuated = np.zeros((self.model.nv, self.dof))
        for col, k in enumerate(self.leg_v + self.wrist_v):
            actuated[k, col] = 1.0
        split = np.linalg.solve(np.hstack([actuated, self.loop_rows().T]), effort)
        return split[: self.dof]

    def inertia_matrix(self, s) -> np.ndarray:
        """M(s) of the Lagrangian in s, in SI (kg, kg m, kg m^2: the kinetic energy is
        s_dot^T M s_dot / 2 with s_dot in m/s and rad/s): the joint-space mass matrix (CRBA) seen
        through the map from the state's rates to the joints' velocities."""
        q = self.configuration(s)
        self._kinematics(q)
        rates = np.linalg.solve(self._state_rows(), np.vstack([np.zeros((9, self.dof)), np.eye(self.dof)]))
        return rates.T @ pin.crba(self.model, self.data, q) @ rates

    def tool_pose(self, s) -> np.ndarray:
        """The tool frame (position in mm, rotation) as a 4 x 4 matrix, from the engine's chain."""
        q = self.configuration(s)
        self._kinematics(q)
        T = self.data.oMf[self.tool_frame].homogeneous.copy()
        T[:3, 3] /= MM
        return T


@functools.lru_cache(maxsize=8)
def _engine(path: str) -> TriceptEngine:
    return TriceptEngine(*load(path))


def engine(geometry_path) -> TriceptEngine:
    """The engine of a geometry file with [dynamics] (built once per path)."""
    return _engine(str(Path(geometry_path).resolve()))


def _per_state(fn, *arrays):
    arrays = [np.asarray(x, dtype=float) for x in arrays]
    shape = np.broadcast_shapes(*(x.shape for x in arrays))
    flat = [np.broadcast_to(x, shape).reshape(-1, shape[-1]) for x in arrays]
    return np.array([fn(*row) for row in zip(*flat)]).reshape(shape)


def engine_forward_dynamics(geometry_path, s, s_dot, tau) -> np.ndarray:
    """s_ddot (mm/s^2, rad/s^2) by Pinocchio's constraint dynamics; arrays of shape (..., DOF)."""
    return _per_state(engine(geometry_path).forward_dynamics, s, s_dot, tau)


def engine_inverse_dynamics(geometry_path, s, s_dot, s_ddot) -> np.ndarray:
    """tau (N, N m) from Pinocchio's RNEA and the loops' constraint Jacobian; shape (..., DOF)."""
    return _per_state(engine(geometry_path).inverse_dynamics, s, s_dot, s_ddot)
