"""The dynamics kernels (docs/dynamics.md): against the second formulation at random states in C
(double, float), Python and CasADi, energy conservation, the power balance, the statics at rest,
forward(inverse(s_ddot)) = s_ddot, and their statuses."""

from pathlib import Path

import mpmath
import numpy as np
import pytest

from derive import geometry, output, pipeline, runtime
from derive.conventions.status import Status
from derive.dynamics.reference import DIGITS, DynamicsReference
from derive.verification import dynamics as verify
from tests.conftest import ROOT, shared

HERE = Path(__file__).parent / "geometries"
GEOMETRIES = {
    "wrist": ROOT / "derive" / "geometries" / "tricept_hp1_wrist.toml",  # the shipped example, friction
    "skewed": HERE / "dynamics_skewed_friction.toml",  # scalene, leg offsets, tilted gravity, friction, no wrist
    "free": HERE / "dynamics_free.toml",  # a wrist, no gravity, no friction
    "point_mass": HERE / "dynamics_point_mass.toml",
}
U = 2.0**-53
SENTINEL = 12345.0


def _build(root: Path) -> dict:
    made = {}
    for key, path in GEOMETRIES.items():
        geo = geometry.load(path)
        gen = pipeline.generate(geo)
        folder = root / key / "out"
        output.write_tree(gen.files, folder)
        libs = {
            prec: runtime.compile_library(folder / "c" / f"{geo.name}.c", prec, folder) for prec in ("double", "float")
        }
        made[key] = (geo, gen, folder, libs)
    return made


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = {}
    for key, (geo, gen, folder, libs) in shared(tmp_path_factory, "dynamics-built", _build).items():
        ks = [
            k
            for k in gen.kernels
            if k.name in ("inverse_dynamics", "forward_dynamics", "gravity_forces", "inertia_matrix", "statics", "jinv")
        ]
        c = {prec: runtime.CLibrary(lib, geo.name, ks, prec) for prec, lib in libs.items()}
        out[key] = (geo, gen, folder, c, runtime.load_python(folder, geo.name))
    return out


def _states(geo, n, seed, rates=300.0, accels=3000.0):
    rng = np.random.default_rng(seed)
    x = np.stack([rng.uniform(*geo.r_range, n), rng.uniform(*geo.alpha_range, n), rng.uniform(*geo.beta_range, n)], -1)
    nw = len(geo.wrist or ())
    lim = np.array([a.limits for a in geo.wrist or ()]).reshape(nw, 2)
    s = np.concatenate([geometry.p_of_x(x), rng.uniform(lim[:, 0], lim[:, 1], (n, nw))], -1)
    sd = np.concatenate([rng.uniform(-rates, rates, (n, 3)), rng.uniform(-2, 2, (n, nw))], -1)
    sdd = np.concatenate([rng.uniform(-accels, accels, (n, 3)), rng.uniform(-20, 20, (n, nw))], -1)
    return s, sd, sdd


@pytest.mark.parametrize("key", list(GEOMETRIES))
def test_the_kernels_agree_with_the_second_formulation(built, key):
    """Every dynamics kernel in C (double and float), Python and CasADi within 2^7 u kappa of the
    d'Alembert formulation in mpmath (scales and kappa: derive.verification.dynamics), with the
    statuses of the workspace test, at random states (2 % of the box beyond its bounds)."""
    geo, gen, folder, _, _ = built[key]
    results = list(verify.results(folder, geo, gen.kernels, n=12, seed=5))
    assert len(results) == 4 * 4 + 3  # p_motion: C double and float, Python (no CasADi export)
    bad = [(r.function, r.language, r.precision, r.max_error, r.status_mismatches) for r in results if not r.passed]
    assert not bad, bad


def test_no_dynamics_section_no_dynamics_kernels():
    gen = pipeline.generate(geometry.load(geometry.DEFAULT_GEOMETRY))
    assert not {"inverse_dynamics", "forward_dynamics", "gravity_forces"} & {k.name for k in gen.kernels}
    assert "_DOF" not in gen.files["c/tricept.h"] and "\nDOF =" not in gen.files["python/tricept.py"]


def test_header_declares_the_contract(built):
    geo, gen, *_ = built["wrist"]
    h = gen.files["c/tricept.h"]
    assert "#define TRICEPT_DOF 6" in h
    for decl in (
        "tricept_status tricept_inverse_dynamics(const tricept_real s[TRICEPT_DOF], const tricept_real "
        "s_dot[TRICEPT_DOF], const tricept_real s_ddot[TRICEPT_DOF], tricept_real tau[TRICEPT_DOF]);",
        "tricept_status tricept_forward_dynamics(const tricept_real s[TRICEPT_DOF], const tricept_real "
        "s_dot[TRICEPT_DOF], const tricept_real tau[TRICEPT_DOF], tricept_real s_ddot[TRICEPT_DOF]);",
        "tricept_status tricept_gravity_forces(const tricept_real s[TRICEPT_DOF], tricept_real tau[TRICEPT_DOF]);",
        "tricept_status tricept_p_motion(const tricept_real p[3], const tricept_real q_dot[3], const tricept_real "
        "q_ddot[3], tricept_real p_dot[3], tricept_real p_ddot[3]);",
    ):
        assert decl in h, decl


def _rk4(c, s, sd, dt, steps):
    n = len(s)
    zero = np.zeros(n)

    def acc(x, v):
        st, (a,) = c.call("forward_dynamics", {"s": x, "s_dot": v, "tau": zero})
        assert st in (Status.OK, Status.OUTSIDE_WORKSPACE), st
        return a

    for _ in range(steps):
        k1v, k1a = sd, acc(s, sd)
        k2v = sd + dt / 2 * k1a
        k2a = acc(s + dt / 2 * k1v, k2v)
        k3v = sd + dt / 2 * k2a
        k3a = acc(s + dt / 2 * k2v, k3v)
        k4v = sd + dt * k3a
        k4a = acc(s + dt * k3v, k4v)
        s = s + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        sd = sd + dt / 6 * (k1a + 2 * k2a + 2 * k3a + k4a)
    return s, sd


def test_energy_is_conserved_without_efforts(built):
    """tau = 0, no friction, no gravity: RK4 at 0.1 ms for 2 s keeps T + V to 1e-9 relative.  RK4's
    global error is O(dt^4): at dt = 1e-4 s and motions of a few rad/s, (omega dt)^4 ~ 1e-14 per
    unit time; the double kernels' rounding adds ~20000 steps x u.  The measured drift is in
    docs/dynamics.md."""
    geo, _, _, c, _ = built["free"]
    ref = DynamicsReference(geo)
    s0 = np.array([150.0, -80.0, 1200.0, 0.3, 0.8, -0.5])
    sd0 = np.array([60.0, -40.0, 30.0, 1.5, -1.0, 2.0])
    E0 = sum(ref.energy(s0, sd0))
    s, sd = _rk4(c["double"], s0, sd0, 1e-4, 20000)
    E1 = sum(ref.energy(s, sd))
    assert float(abs(E1 - E0) / abs(E0)) <= 1e-9, (E0, E1)
    assert np.linalg.norm(s[:3] - s0[:3]) > 10.0  # it moved


@pytest.mark.parametrize("key", ["skewed", "wrist"])
def test_power_balance(built, key):
    """The actuators' power tau . qdot equals dE/dt plus the friction's loss b qdot^2 + c |qdot|:
    dE/dt from the reference's energies along s(t) = s + s_dot t + s_ddot t^2 / 2 by a central
    difference in mpmath (error ~1e-16), the efforts from the Python kernel (error 2^7 u kappa of the
    terms summed): relative to sum |tau_k qdot_k|, 1e-11 bounds 2^7 u times kappa <= 100."""
    geo, _, _, _, py = built[key]
    ref = DynamicsReference(geo)
    s, sd, sdd = _states(geo, 5, seed=3)
    tau = py.inverse_dynamics(s, sd, sdd)
    for i in range(len(s)):
        qdot, _ = ref.joint_rates(s[i], sd[i])
        with mpmath.workdps(DIGITS):
            h = mpmath.mpf("1e-8")  # truncation ~h^2 = 1e-16, the energies' own error 1e-24 / h

            def energy(t, i=i):
                x = [
                    mpmath.mpf(float(a)) + mpmath.mpf(float(b)) * t + mpmath.mpf(float(cc)) * t * t / 2
                    for a, b, cc in zip(s[i], sd[i], sdd[i])
                ]
                v = [mpmath.mpf(float(b)) + mpmath.mpf(float(cc)) * t for b, cc in zip(sd[i], sdd[i])]
                return sum(ref.energy(x, v))

            dE = (energy(h) - energy(-h)) / (2 * h)
            power = sum(mpmath.mpf(float(t)) * q for t, q in zip(tau[i], qdot))
            loss = sum(ref.viscous[k] * q * q + ref.coulomb[k] * abs(q) for k, q in enumerate(qdot))
            scale = sum(abs(mpmath.mpf(float(t)) * q) for t, q in zip(tau[i], qdot))
            assert float(abs(power - loss - dE) / scale) <= 1e-11, (i, power, loss, dE)


def test_statics_at_rest(built):
    """Massless legs and tube, the moving body's centre of mass at O_3: at rest the leg forces are
    the statics of eq. (11) for the body's weight, f = J^-T tau = -m g.  Both kernels are double
    within 2^7 u kappa (kappa = cond(J^-1) < 20 over this workspace): 1e-12 relative."""
    geo, _, _, _, py = built["point_mass"]
    s, _, _ = _states(geo, 200, seed=9)
    tau = py.gravity_forces(s)
    f = py.statics(s, tau)
    weight = -geo.dynamics.moving.mass * np.array(geo.dynamics.gravity)
    assert np.max(np.abs(f - weight)) <= 1e-12 * np.linalg.norm(weight) * 20


@pytest.mark.parametrize("key", list(GEOMETRIES))
def test_forward_inverts_inverse(built, key):
    """forward_dynamics(s, s_dot, inverse_dynamics(s, s_dot, s_ddot)) = s_ddot (friction included:
    both read the same qdot), in the Python kernels.  The error bound is 2^7 u kappa_M kappa_J times
    the size |s_ddot| + |M^-1| |Q| of what is solved, kappa_M the condition number of the inertia
    matrix scaled to a unit diagonal, kappa_J cond(J^-1)."""
    geo, _, _, _, py = built[key]
    s, sd, sdd = _states(geo, 200, seed=4)
    tau, st = py.inverse_dynamics(s, sd, sdd, return_status=True)
    back, st2 = py.forward_dynamics(s, sd, tau, return_status=True)
    assert np.all(st == Status.OK) and np.all(st2 == Status.OK)
    n = s.shape[-1]
    M = py.inertia_matrix(s).reshape(-1, n, n)
    d = 1 / np.sqrt(np.einsum("kii->ki", M))
    kM = np.linalg.cond(M * d[:, :, None] * d[:, None, :], np.inf)
    kJ = np.linalg.cond(py.jinv(s[:, :3]), np.inf)
    size = np.max(np.abs(sdd), -1) + np.max(np.abs(py.forward_dynamics(s, sd, np.zeros_like(tau))), -1)
    err = np.max(np.abs(back - sdd), -1)
    assert np.all(err <= 2**7 * U * kM * kJ * size), np.max(err / (U * kM * kJ * size))


def test_statuses(built):
    """Non-finite input: INVALID_INPUT, outputs untouched; outside the box: OUTSIDE_WORKSPACE, written."""
    geo, _, _, c, py = built["wrist"]
    s, sd, sdd = _states(geo, 1, seed=1)
    for prec in ("double", "float"):
        for arg in ("s", "s_dot", "s_ddot"):
            for j in range(6):
                args = {"s": s[0].copy(), "s_dot": sd[0].copy(), "s_ddot": sdd[0].copy()}
                args[arg][j] = np.nan
                st, (tau,) = c[prec].call("inverse_dynamics", args, sentinel=SENTINEL)
                assert st == Status.INVALID_INPUT and np.all(tau == SENTINEL), (prec, arg, j)
        far = {"s": s[0] * np.array([3.0, 3.0, 3.0, 1, 1, 1]), "s_dot": sd[0], "tau": np.zeros(6)}
        st, (acc,) = c[prec].call("forward_dynamics", far, sentinel=SENTINEL)
        assert st == Status.OUTSIDE_WORKSPACE and np.all(np.isfinite(acc)) and not np.any(acc == SENTINEL)
    bad = s.copy()
    bad[0, 4] = np.inf
    out, st = py.gravity_forces(bad, return_status=True)
    assert st[0] == Status.INVALID_INPUT and np.all(np.isnan(out))


def test_docs_quote_the_operation_counts(built):
    """docs/dynamics.md's table: the shipped wrist machine's counts, from its manifest."""
    import json

    from tests import docs_facts

    _, gen, *_ = built["wrist"]
    ops = json.loads(gen.files["manifest.json"])["functions"]
    rows = [
        [fn] + [str(ops[fn][c]) for c in ("add", "mul", "div", "sqrt", "sin", "cos")]
        for fn in ("inverse_dynamics", "forward_dynamics", "gravity_forces", "inertia_matrix", "p_motion")
    ]
    docs_facts.check_table("dynamics.ops", rows)
