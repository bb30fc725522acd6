"""The Pinocchio model of tests/dynamics/pinocchio_tricept.py: first its own checks (the same
frames as the project's kinematics, the same energy as the contract's bodies written out
independently, a consistent mass matrix, the loops closed at position, velocity and acceleration
level, the statics of eq. (11), energy conservation), then the comparison that it exists for: the
generated dynamics kernels against it.  The comparison runs for
a geometry with and without a wrist, with friction off (the engine has no friction), and skips
while the generator does not yet take a [dynamics] table."""

import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from derive import geometry, output, pipeline, runtime
from derive.machine import NumpyMachine
from tests.conftest import machine_poses, shared
from tests.dynamics import pinocchio_tricept as engine_module
from tests.dynamics.pinocchio_tricept import MM, Dynamics, LegBody, RigidBody, TriceptEngine

HERE = Path(__file__).parent / "geometries"
WRIST = HERE / "dynamics_wrist.toml"  # the shipped wrist machine with the bodies
SKEWED = HERE / "dynamics_skewed.toml"  # scalene, no wrist, tilted gravity
GEOMETRIES = {"wrist": WRIST, "skewed": SKEWED}


def random_states(geo, count, seed):
    """States inside the workspace and the wrist's limits, rates of a fast machining move (up to
    0.5 m/s and 2 rad/s) and efforts of the order of the machine's weight (kN) and of a wrist
    motor (N m)."""
    rng = np.random.default_rng(seed)
    n = len(geo.wrist or ())
    if n:
        p, theta = machine_poses(NumpyMachine(geo), count, seed)
        s = np.hstack([p, theta])
    else:
        r = rng.uniform(*geo.r_range, count)
        al, be = rng.uniform(*geo.alpha_range, count), rng.uniform(*geo.beta_range, count)
        s = geometry.p_of_x(np.stack([r, al, be], -1))
    scale = np.array([500.0] * 3 + [2.0] * n)
    s_dot = rng.uniform(-1.0, 1.0, s.shape) * scale
    tau = rng.uniform(-1.0, 1.0, s.shape) * np.array([3000.0] * 3 + [20.0] * n)
    return s, s_dot, tau


@pytest.fixture(scope="module", params=sorted(GEOMETRIES))
def engine_path(request):
    return GEOMETRIES[request.param]


@pytest.fixture(scope="module")
def engine(engine_path):
    return engine_module.engine(engine_path)


# --- the engine's own checks --------------------------------------------------------------------


def test_engine_bodies_sit_where_the_project_puts_them(engine):
    """The configuration made from a state closes the three loops, gives the platform the
    project's R(p) and the legs the project's lengths, and (with a wrist) puts the tool where
    derive.machine's product of exponentials does.  Tolerance: 1e-12 relative to the machine's
    size (each quantity is a few operations on numbers of order 1 m; rounding is 1e-16)."""
    s, s_dot, _ = random_states(engine.geo, 20, seed=1)
    size = engine.geo.r_range[1]
    nm = NumpyMachine(engine.geo) if engine.n else None
    for si, sdi in zip(s, s_dot):
        q = engine.configuration(si)
        v = engine.velocity(q, sdi)
        gap, vel, _ = engine.loop_residual(q, v)
        assert gap <= 1e-12 * size * MM and vel <= 1e-12 * np.abs(sdi).max() * MM
        s_back, s_dot_back, _ = engine.state(q, v)
        assert np.allclose(s_back, si, rtol=0.0, atol=1e-12 * size)
        assert np.allclose(s_dot_back, sdi, rtol=0.0, atol=1e-12 * np.abs(sdi).max())
        R = engine.data.oMf[engine.platform_frame].rotation
        assert np.abs(R - geometry.rotation(geometry.x_of_p(si[:3]))).max() <= 1e-12
        lengths = [q[engine.model.idx_qs[j]] / MM for j in engine.pistons]
        a, b = np.array(engine.geo.base_points), np.array(engine.geo.platform_points)
        expected = np.linalg.norm(si[:3] + b @ R.T - a, axis=-1)
        assert np.allclose(lengths, expected, rtol=0.0, atol=1e-12 * size)
        if nm is not None:
            T = engine.tool_pose(si)
            T_project = nm.tool_pose(si[:3], si[3:])
            assert np.allclose(T[:3, 3], T_project[:3], rtol=0.0, atol=1e-12 * size)
            assert np.allclose(T[:3, :3].ravel(), T_project[3:], rtol=0.0, atol=1e-12)


def _rodrigues(w, angle):
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def contract_bodies(geo, dyn, s):
    """[(mass, com in frame 0 (m), rotation of the inertia's axes, inertia (kg m^2))] of every body
    at the state s (mm, rad), written from docs/dynamics.md's model alone (R trig-free in p; a leg
    body carries its unit axis u instead of a rotation, and its transverse inertia): no Pinocchio,
    no project kernel.  Algebraic in s, so that a complex step differentiates it exactly."""
    p = s[:3] * MM
    rho, r = np.sqrt(p[0] ** 2 + p[2] ** 2), np.sqrt(p @ p)
    sa, ca, sb, cb = p[0] / rho, p[2] / rho, p[1] / r, rho / r
    R = np.array([[ca, -sa * sb, sa * cb], [0.0 * ca, cb, sb], [-sa, -ca * sb, ca * cb]])
    bodies = [
        (dyn.moving.mass, p + R @ np.array(dyn.moving.com), R, np.array(dyn.moving.inertia)),
        (dyn.tube.mass, R @ np.array(dyn.tube.com), R, np.array(dyn.tube.inertia)),
    ]
    for a, b in zip(geo.base_points, geo.platform_points):
        a = np.array(a) * MM
        B = p + R @ (np.array(b) * MM)
        d = B - a
        u = d / np.sqrt(d @ d)
        bodies.append((dyn.cylinder.mass, a + dyn.cylinder.com * u, u, dyn.cylinder.inertia))
        bodies.append((dyn.piston.mass, B - dyn.piston.com * u, u, dyn.piston.inertia))
    G = np.eye(4, dtype=s.dtype)
    G[:3, :3], G[:3, 3] = R, p
    for j, (axis, body) in enumerate(zip(geo.wrist or (), dyn.wrist)):
        E = np.eye(4, dtype=s.dtype)
        E[:3, :3] = _rodrigues(np.array(axis.unit), s[3 + j])
        E[:3, 3] = (np.eye(3) - E[:3, :3]) @ (np.array(axis.point) * MM)
        G = G @ E
        bodies.append((body.mass, G[:3, :3] @ np.array(body.com) + G[:3, 3], G[:3, :3], np.array(body.inertia)))
    return bodies


def contract_energy(geo, dyn, s, s_dot) -> tuple[float, float]:
    """(kinetic, potential) energy (J) of the contract's bodies: velocities by a complex step
    along s_dot (exact to rounding), a leg body's angular velocity u x u_dot."""
    step = 1e-30
    moving = contract_bodies(geo, dyn, s + 1j * step * s_dot)
    kinetic = potential = 0.0
    for mass, com, axes, inertia in moving:
        x, x_dot = com.real, com.imag / step
        potential -= mass * np.dot(dyn.gravity, x)
        kinetic += 0.5 * mass * x_dot @ x_dot
        if axes.ndim == 1:  # a leg body: u and its rate
            w = np.cross(axes.real, axes.imag / step)
            kinetic += 0.5 * inertia * w @ w
        else:
            Q, Q_dot = axes.real, axes.imag / step
            W = Q_dot @ Q.T  # [omega]x, frame 0
            w = np.array([W[2, 1], W[0, 2], W[1, 0]])
            kinetic += 0.5 * w @ (Q @ inertia @ Q.T) @ w
    return kinetic, potential


def test_engine_energy_is_the_contracts(engine):
    """The engine's kinetic and potential energy at the configuration and velocity made from a
    state equal those of docs/dynamics.md's bodies written out independently (contract_energy):
    the engine models the contract's masses, centres of mass and inertias; and its inertia matrix
    in s gives the same kinetic energy.  Tolerance: 1e-12 relative to the kinetic energy and to the
    potential's terms (m |g| |com|) (measured: 1e-15)."""
    s, s_dot, _ = random_states(engine.geo, 20, seed=8)
    scale = (
        sum(b[0] for b in contract_bodies(engine.geo, engine.dyn, s[0]))
        * np.linalg.norm(engine.dyn.gravity)
        * engine.geo.r_range[1]
        * MM
    )
    for si, sdi in zip(s, s_dot):
        q = engine.configuration(si)
        v = engine.velocity(q, sdi)
        kinetic, potential = contract_energy(engine.geo, engine.dyn, si.astype(complex), sdi)
        assert kinetic > 1.0
        assert abs(pin.computeKineticEnergy(engine.model, engine.data, q, v) - kinetic) <= 1e-12 * kinetic
        assert abs(pin.computePotentialEnergy(engine.model, engine.data, q) - potential) <= 1e-12 * scale
        rate = np.concatenate([sdi[:3] * MM, sdi[3:]])  # SI
        M = engine.inertia_matrix(si)
        assert np.abs(M - M.T).max() <= 1e-12 * np.abs(M).max()
        assert abs(0.5 * rate @ M @ rate - kinetic) <= 1e-12 * kinetic


def complex_step_gradient(fn, x) -> np.ndarray:
    """d fn / d x (a real function of a real vector, algebraic or analytic in x) by complex steps:
    exact to rounding (no difference is taken)."""
    step = 1e-30
    return np.array([np.imag(fn(x + 1j * step * e)) / step for e in np.eye(len(x))]).T


def test_engine_holding_efforts_are_the_potentials_gradient(engine):
    """At rest the efforts that hold the machine (the engine's inverse dynamics at s_dot = s_ddot = 0)
    balance gravity by virtual work, for every body with its mass: J^-T f = dV/dp and
    tau_wrist = dV/dtheta, with V the contract's potential (contract_bodies) and J^-1 = dq/dp of the
    leg lengths |p + R b_i - a_i|, both differentiated by complex steps, independently of
    Pinocchio.  Tolerance: 1e-10 relative to the largest generalized force (J^-1's condition number
    is at most 11 at these states and the complex steps are exact; measured 1e-15)."""
    geo, dyn = engine.geo, engine.dyn
    a, b = np.array(geo.base_points) * MM, np.array(geo.platform_points) * MM

    def potential(s_si):
        s = np.concatenate([s_si[:3] / MM, s_si[3:]])
        return -sum(mass * np.dot(dyn.gravity, com) for mass, com, _, _ in contract_bodies(geo, dyn, s))

    def legs(p_si):
        R = contract_bodies(geo, dyn, np.concatenate([p_si / MM, np.zeros(engine.n, dtype=p_si.dtype)]))[0][2]
        d = p_si + b @ R.T - a
        return np.sqrt(np.sum(d * d, axis=-1))

    s, _, _ = random_states(geo, 10, seed=12)
    zero = np.zeros(engine.dof)
    for si in s:
        tau = engine.inverse_dynamics(si, zero, zero)
        s_si = np.concatenate([si[:3] * MM, si[3:]])
        dV = complex_step_gradient(lambda x: np.array([potential(x)]), s_si.astype(complex))[0]
        jinv = complex_step_gradient(legs, s_si[:3].astype(complex))
        generalized = np.concatenate([jinv.T @ tau[:3], tau[3:]])
        assert np.allclose(generalized, dV, rtol=0.0, atol=1e-10 * np.abs(dV).max())


def test_engine_mass_matrix_is_the_kinetic_energys(engine):
    """CRBA's mass matrix is the Hessian of Pinocchio's kinetic energy in v (by polarization: exact
    for a quadratic form), and M a + h equals RNEA: this guards the joints' numbering (Pinocchio's
    CRBA gives a wrong matrix when a subtree's joints are not numbered consecutively).
    Tolerance: 1e-12 relative to the largest entry (sums of a few dozen products)."""
    m, d = engine.model, engine.model.createData()
    s, s_dot, _ = random_states(engine.geo, 3, seed=2)
    rng = np.random.default_rng(2)
    for si, sdi in zip(s, s_dot):
        q = engine.configuration(si)
        v = engine.velocity(q, sdi)
        M = pin.crba(m, d, q).copy()
        eye = np.eye(m.nv)
        diag = np.array([2.0 * pin.computeKineticEnergy(m, d, q, eye[i]) for i in range(m.nv)])
        polar = np.array(
            [
                [pin.computeKineticEnergy(m, d, q, eye[i] + eye[j]) - 0.5 * (diag[i] + diag[j]) for j in range(m.nv)]
                for i in range(m.nv)
            ]
        )
        np.fill_diagonal(polar, diag)
        scale = np.abs(M).max()
        assert np.abs(M - polar).max() <= 1e-12 * scale
        acc = rng.normal(size=m.nv)
        lhs = M @ acc + pin.nonLinearEffects(m, d, q, v)
        rhs = pin.rnea(m, d, q, v, acc)
        assert np.abs(lhs - rhs).max() <= 1e-12 * max(np.abs(rhs).max(), scale)


def test_engine_constraint_dynamics_keeps_the_loops_and_inverts(engine, engine_path):
    """Pinocchio's constraint dynamics at random states: the pistons' ends and the platform points
    B_i have the same classical acceleration, and the engine's inverse dynamics (RNEA and the loops'
    reactions, no mass matrix inverted) gives back the efforts.  Tolerances: 1e-10 relative to the
    accelerations and efforts: one KKT solve (24 x 24 with the three-axis wrist, 21 x 21 without) whose condition
    number is below 1e4 here, so rounding can cost 1e-12; measured 2e-14 and 5e-15."""
    s, s_dot, tau = random_states(engine.geo, 20, seed=3)
    for si, sdi, ti in zip(s, s_dot, tau):
        q = engine.configuration(si)
        v = engine.velocity(q, sdi)
        acc = engine.joint_accelerations(q, v, ti)
        _, _, loop = engine.loop_residual(q, v, acc)
        assert loop <= 1e-10 * np.abs(acc).max()
        s_ddot = engine.state(q, v, acc)[2]
        assert np.allclose(engine.inverse_dynamics(si, sdi, s_ddot), ti, rtol=0.0, atol=1e-10 * np.abs(ti).max())
    # the module's functions: the same engine, state by state over the leading dimensions
    batch = engine_module.engine_forward_dynamics(engine_path, s, s_dot, tau)
    assert np.array_equal(batch, [engine.forward_dynamics(*row) for row in zip(s, s_dot, tau)])


@pytest.mark.parametrize("wrist", [False, True])
def test_engine_statics_is_eq_11(py_kernels, wrist):
    """At rest, with massless legs, tube and wrist and the moving body's centre of mass at O_3, the
    leg forces that hold the machine still (the engine's inverse dynamics for s_dot = s_ddot = 0)
    balance the weight by virtual work: J^-T f = -m g, with the generated statics kernel (f = J^-T tau,
    eq. (11)) of the default geometry; the wrist torques vanish.  A tilted gravity, so that every
    component counts.  Tolerance: 1e-10 relative to the weight (two 3 x 3 solves)."""
    geo = geometry.load(
        geometry.DEFAULT_GEOMETRY if not wrist else Path(geometry.DEFAULT_GEOMETRY).with_name("tricept_hp1_wrist.toml")
    )
    n = len(geo.wrist or ())
    massless = RigidBody(0.0, (0.0, 0.0, 0.0), ((0.0,) * 3,) * 3)
    gravity = np.array([1.5, -2.0, -9.5])
    mass = 95.0
    moving = RigidBody(mass, (0.0, 0.0, 0.0), ((2.1, 0.0, 0.0), (0.0, 2.3, 0.0), (0.0, 0.0, 1.4)))
    leg = LegBody(0.0, 0.3, 0.0)
    eng = TriceptEngine(geo, Dynamics(tuple(gravity), moving, massless, leg, leg, (massless,) * n))
    s, _, _ = random_states(geo, 20, seed=4)
    weight = mass * gravity
    zero = np.zeros(3 + n)
    for si in s:
        tau = eng.inverse_dynamics(si, zero, zero)
        assert np.allclose(py_kernels.statics(si[:3], tau[:3]), -weight, rtol=0.0, atol=1e-10 * np.linalg.norm(weight))
        assert np.allclose(tau[3:], 0.0, rtol=0.0, atol=1e-10 * np.linalg.norm(weight) * geo.r_range[1] * MM)
    # the engine's forward dynamics cannot take the massless bodies (Pinocchio factorises the
    # joint-space mass matrix) and says so instead of answering
    with pytest.raises(ValueError, match="massless body"):
        eng.forward_dynamics(s[0], zero, tau)


@pytest.mark.parametrize("path", [WRIST, SKEWED], ids=["wrist", "skewed"])
def test_engine_conserves_energy(path):
    """Pinocchio's constraint dynamics with tau = 0, integrated by 4th-order Runge-Kutta in the
    engine's own coordinates (q, v; no projection onto the loops) at 0.1 ms for 0.3 s: thrown up at
    1.5 m/s from the workspace's centre with random rates, the machine rises and falls back inside
    the workspace.  Kinetic + potential energy stays within 1e-9 of the energy that changes form
    during the run (the largest kinetic energy; the total's zero is arbitrary), and the loops stay
    closed to 1e-9 mm (RK4's local error is h^5 times the fifth derivative, here far below rounding;
    the drift is rounding's).  Measured: 2e-14 relative and 1e-11 mm."""
    eng = engine_module.engine(path)
    _, s_dot, _ = random_states(eng.geo, 1, seed=5)
    s = geometry.p_of_x(eng.geo.centre_x)
    if eng.n:
        s = np.concatenate([s, NumpyMachine(eng.geo).limits.mean(axis=1) + 0.3])
    s_dot = s_dot[0] + np.r_[0.0, 0.0, 1500.0, [0.0] * eng.n]
    q = eng.configuration(s)
    v = eng.velocity(q, s_dot)
    zero = np.zeros(eng.dof)
    h, steps = 1e-4, 3000

    def rate(q_, v_):
        return v_, eng.joint_accelerations(q_, v_, zero).copy()

    e0 = eng.energy(q, v)
    kinetic, worst = pin.computeKineticEnergy(eng.model, eng.data, q, v), 0.0
    for step in range(steps):
        k1 = rate(q, v)
        k2 = rate(q + 0.5 * h * k1[0], v + 0.5 * h * k1[1])
        k3 = rate(q + 0.5 * h * k2[0], v + 0.5 * h * k2[1])
        k4 = rate(q + h * k3[0], v + h * k3[1])
        q = q + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        v = v + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        if step % 100 == 99:
            kinetic = max(kinetic, pin.computeKineticEnergy(eng.model, eng.data, q, v))
            worst = max(worst, abs(eng.energy(q, v) - e0))
    gap, _, _ = eng.loop_residual(q)
    end = eng.state(q, v)[0]
    assert eng.geo.contains_p(end[:3])  # the run stays where the machine works
    assert np.linalg.norm(end[:3] - s[:3]) > 50.0  # and moves
    assert worst <= 1e-9 * kinetic
    assert gap <= 1e-9 * MM


def test_engine_reads_the_dynamics_table():
    """The engine's reading of [dynamics]: SI units, the default gravity, the wrist bodies in order."""
    geo, dyn = engine_module.load(WRIST)
    assert len(dyn.wrist) == len(geo.wrist) == 3
    assert dyn.moving.mass == 95.0 and dyn.moving.com == pytest.approx((0.0, 0.0, -0.14), abs=1e-15)
    assert dyn.cylinder.com == pytest.approx(0.35, abs=1e-15) and dyn.piston.inertia == 0.5
    assert dyn.gravity == (0.0, 0.0, -9.81)
    table = {k: v for k, v in tomllib.loads(WRIST.read_text())["dynamics"].items() if k != "gravity"}
    assert engine_module.dynamics_of(table).gravity == engine_module.DEFAULT_GRAVITY


# --- the generated kernels against the engine ---------------------------------------------------


def generated_dynamics(path, tmp_path_factory, name):
    """(the generated Python module of the geometry, the engine), generated once per test session
    (conftest.shared), or a skip while the generator does not take a [dynamics] table (any other
    refusal of the file fails the test)."""
    try:
        geo = geometry.load(path)
    except geometry.GeometryError as exc:
        if exc.key == "dynamics" and "unknown key" in exc.problem:
            pytest.skip("the geometry loader does not take [dynamics] yet")
        raise

    def make(folder):
        output.write_tree(pipeline.generate(geo).files, folder / "out")
        return folder / "out"

    module = runtime.load_python(shared(tmp_path_factory, name, make), geo.name)
    if not hasattr(module, "forward_dynamics"):
        pytest.skip("the generated module has no forward_dynamics yet")
    return module, engine_module.engine(path)


@pytest.fixture(scope="module", params=sorted(GEOMETRIES))
def kernels_and_engine(request, tmp_path_factory):
    return generated_dynamics(GEOMETRIES[request.param], tmp_path_factory, f"dynamics-{request.param}")


def test_forward_dynamics_agrees_with_the_engine(kernels_and_engine):
    """The generated forward_dynamics against Pinocchio's constraint dynamics at random workspace
    states, rates and efforts, friction off: 1e-8 relative to the acceleration's size (the issue's
    bound, for two independent formulations in double; the engine's own forward-inverse round trip
    closes to 5e-15)."""
    kernels, eng = kernels_and_engine
    s, s_dot, tau = random_states(eng.geo, 50, seed=6)
    got = kernels.forward_dynamics(s, s_dot, tau)
    for si, sdi, ti, gi in zip(s, s_dot, tau, got):
        expected = eng.forward_dynamics(si, sdi, ti)
        assert np.abs(gi - expected).max() <= 1e-8 * np.abs(expected).max()


def test_inertia_matrix_agrees_with_the_engine(kernels_and_engine):
    """The generated inertia_matrix (M(s) in SI, for computed-torque control), where it exists,
    against the engine's (CRBA through the map from s_dot to the joints' velocities): 1e-8 relative
    to its largest entry."""
    kernels, eng = kernels_and_engine
    if not hasattr(kernels, "inertia_matrix"):
        pytest.skip("the generated module has no inertia_matrix")
    s, _, _ = random_states(eng.geo, 20, seed=10)
    got = kernels.inertia_matrix(s).reshape(len(s), eng.dof, eng.dof)
    for si, gi in zip(s, got):
        expected = eng.inertia_matrix(si)
        assert np.abs(gi - expected).max() <= 1e-8 * np.abs(expected).max()


def test_inverse_dynamics_and_gravity_agree_with_the_engine(kernels_and_engine):
    """The generated inverse_dynamics against the engine's (RNEA and the loops' reactions), and
    gravity_forces, the efforts that hold the machine at rest, against the engine's inverse
    dynamics at s_dot = s_ddot = 0: 1e-8 relative to the efforts' size."""
    kernels, eng = kernels_and_engine
    s, s_dot, _ = random_states(eng.geo, 50, seed=7)
    rng = np.random.default_rng(7)
    s_ddot = rng.uniform(-1.0, 1.0, s.shape) * np.array([5000.0] * 3 + [20.0] * eng.n)  # 5 m/s^2, 20 rad/s^2
    got = kernels.inverse_dynamics(s, s_dot, s_ddot)
    held = kernels.gravity_forces(s)
    zero = np.zeros(eng.dof)
    for si, sdi, sddi, gi, hi in zip(s, s_dot, s_ddot, got, held):
        expected = eng.inverse_dynamics(si, sdi, sddi)
        assert np.abs(gi - expected).max() <= 1e-8 * np.abs(expected).max()
        expected = eng.inverse_dynamics(si, zero, zero)
        assert np.abs(hi - expected).max() <= 1e-8 * np.abs(expected).max()


def test_shipped_wrist_machine_agrees_with_the_engine_at_rest(tmp_path_factory):
    """The shipped wrist machine's own [dynamics] (with its friction): at rest friction vanishes
    (b qdot + c sign(qdot) with qdot = 0), so there the generated forward_dynamics and
    gravity_forces must agree with the engine, which has none: 1e-8 relative as above."""
    path = geometry.DEFAULT_GEOMETRY.with_name("tricept_hp1_wrist.toml")
    if "dynamics" not in tomllib.loads(path.read_text(encoding="utf-8")):
        pytest.skip(f"{path.name} has no [dynamics] table yet")
    kernels, eng = generated_dynamics(path, tmp_path_factory, "dynamics-shipped-wrist")
    s, _, tau = random_states(eng.geo, 30, seed=9)
    zero = np.zeros_like(s)
    got, held = kernels.forward_dynamics(s, zero, tau), kernels.gravity_forces(s)
    for si, ti, gi, hi in zip(s, tau, got, held):
        expected = eng.forward_dynamics(si, zero[0], ti)
        assert np.abs(gi - expected).max() <= 1e-8 * np.abs(expected).max()
        expected = eng.inverse_dynamics(si, zero[0], zero[0])
        assert np.abs(hi - expected).max() <= 1e-8 * np.abs(expected).max()
