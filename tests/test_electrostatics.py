"""Multi-sphere electrostatics (physics/electrostatics.py) against independent references:
a plain numpy MSM (tests/msm_reference.py), a closed form, Basilisk's documented msmForceTorque
unit-test values, the existing point-charge truth model, and the energy (virtual work) method."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from msm_reference import KC, mrp_to_dcm, msm
from scipy import constants as sc

from coulomb_formation.models import cartesian
from coulomb_formation.physics import electrostatics as es


def boom_craft(axis=(0.0, 1.0, 0.0)):
    """The design notes' craft: a 1 m body sphere and two 0.5 m boom spheres at +-1.5 m."""
    a = np.asarray(axis)
    return [((0.0, 0.0, 0.0), 1.0), (tuple(1.5 * a), 0.5), (tuple(-1.5 * a), 0.5)]


def solve(positions, craft, potentials, kc=KC, lam=np.inf):
    layout = es.sphere_layout(craft)
    out = es.solve_electrostatics(
        jnp.asarray(positions, dtype=float), jnp.asarray(potentials, dtype=float), layout, kc, lam
    )
    return layout, out


@pytest.mark.slow
@pytest.mark.parametrize("lam", [np.inf, 150.0, 20.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_plain_numpy_msm(seed, lam):
    rng = np.random.default_rng(seed)
    n = 3
    positions = rng.normal(scale=15.0, size=(n, 3))
    craft = []
    for _ in range(n):
        spheres = [((0.0, 0.0, 0.0), float(rng.uniform(0.5, 1.5)))]
        for _ in range(int(rng.integers(0, 3))):
            d = rng.normal(size=3)
            spheres.append((tuple(2.5 * d / np.linalg.norm(d)), float(rng.uniform(0.2, 0.6))))
        craft.append(spheres)
    v = rng.uniform(-40e3, 40e3, size=n)
    layout, out = solve(positions, craft, v, lam=lam)
    q_ref, f_ref, t_ref, c_ref = msm(positions, craft, v, lam=lam)
    np.testing.assert_allclose(out.sphere_charges_C, np.concatenate(q_ref), rtol=1e-12)
    np.testing.assert_allclose(out.forces_N, f_ref, rtol=1e-10, atol=1e-12 * np.abs(f_ref).max())
    np.testing.assert_allclose(out.torques_Nm, t_ref, rtol=1e-10, atol=1e-12 * np.abs(t_ref).max())
    np.testing.assert_allclose(out.capacitance_F, c_ref, rtol=1e-12)
    np.testing.assert_allclose(out.capacitance_F @ v, out.craft_charges_C, rtol=1e-12)
    # Newton's third law: no net electrostatic force on the formation
    assert np.abs(np.asarray(out.forces_N).sum(axis=0)).max() < 1e-12 * np.abs(f_ref).max()


@pytest.mark.slow
def test_isolated_boom_craft_closed_form():
    """Alone, by symmetry: body q_b, booms q_s each, with R_b = 1, R_s = 0.5, d = 1.5, 3 m:
    q_b + (4/3) q_s = V/k_c and (2/3) q_b + (2 + 1/3) q_s = V/k_c (times 1 m), so
    q_b = (9/13) V/k_c, q_s = (3/13) V/k_c: the body holds 9/13 of an isolated 1 m sphere's
    4 pi eps0 V = 3.338 uC at 30 kV, i.e. 2.311 uC (the design notes' 2.35 uC is the value with
    oppositely charged neighbours, see the next test)."""
    _, out = solve([[0.0, 0.0, 0.0]], [boom_craft()], [30e3])
    isolated = 4 * np.pi * sc.epsilon_0 * 1.0 * 30e3
    assert isolated == pytest.approx(3.3380e-6, rel=1e-4)
    q = np.asarray(out.sphere_charges_C)
    np.testing.assert_allclose(q, isolated * np.array([9, 3, 3]) / 13, rtol=1e-12)
    assert q[0] == pytest.approx(2.3109e-6, rel=1e-4)
    np.testing.assert_allclose(out.capacitance_F, [[15 / 13 / KC]], rtol=1e-12)


@pytest.mark.slow
def test_boom_craft_in_the_paper_formation():
    """Three boom craft on the radial line at the paper's 40 m / 30 m spacing, booms along-track,
    potentials (+30, -30, +30) kV (the tension pattern): end bodies hold 2.343 and 2.367 uC,
    the middle -2.470 uC (numpy reference); all at +30 kV, 2.16-2.21 uC."""
    positions = [[40.0, 0, 0], [0.0, 0, 0], [-30.0, 0, 0]]
    craft = [boom_craft()] * 3
    for v, expected in [((30e3, -30e3, 30e3), (2.343, -2.470, 2.367)), ((30e3,) * 3, None)]:
        _, out = solve(positions, craft, v)
        q_ref = msm(positions, craft, v)[0]
        bodies = np.asarray(out.sphere_charges_C)[[0, 3, 6]]
        np.testing.assert_allclose(bodies, [q[0] for q in q_ref], rtol=1e-12)
        if expected is not None:
            np.testing.assert_allclose(bodies * 1e6, expected, atol=1.5e-3)
        else:
            assert np.all((bodies > 2.16e-6) & (bodies < 2.22e-6))


@pytest.mark.slow
def test_basilisk_msm_unit_test_values():
    """Basilisk's msmForceTorque unit test (src/simulation/dynamics/msmForceTorque/_UnitTest/
    test_msmForceTorque.py, k_c = 8.99e9): three craft with MRP attitudes, 2-3 spheres each, at
    30, -10, 20 kV; its hand-computed forces (inertial) and torques (body axes) to 1e-4. The
    attitude is applied here by rotating the body-frame offsets into the frame of the positions
    (the model has no attitude of its own) and the torques back into body axes."""
    positions = [[10.0, 2.0, 3.0], [-10.0, -2.0, 3.0], [1.0, 1.0, 0.0]]
    mrps = [[0.1, 0.2, 0.3], [-0.1, 0.2, 0.3], [0.1, 0.2, -0.3]]
    body_offsets = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [14.0, 5.0, 6.0]]
    radii = [1.0, 2.0, 1.5]
    counts = [2, 3, 2]
    craft = [
        [(tuple(mrp_to_dcm(mrps[c]).T @ np.array(body_offsets[k])), radii[k]) for k in range(n)]
        for c, n in enumerate(counts)
    ]
    _, out = solve(positions, craft, [30e3, -10e3, 20e3], kc=8.99e9)
    f_truth = [
        [6.48179e-05, 0.00147205, 0.000924806],
        [0.00107182, -0.000240543, 0.000110224],
        [-0.00113664, -0.00123151, -0.00103503],
    ]
    tau_truth = [
        [-0.00268192, 0.00295288, -0.000603687],
        [0.00688387, -0.00209438, -0.00647544],
        [0.00581629, 0.007876, -0.00986612],
    ]
    tau_body = [mrp_to_dcm(mrps[c]) @ np.asarray(out.torques_Nm[c]) for c in range(3)]
    np.testing.assert_allclose(out.forces_N, f_truth, rtol=1e-4)
    np.testing.assert_allclose(tau_body, tau_truth, rtol=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("lam", [np.inf, 100.0])
def test_single_spheres_reproduce_the_point_charge_truth_model(lam):
    """One sphere per craft carrying Q: V = C^-1 Q puts exactly Q on each sphere, and the forces
    are models/cartesian.py's `coulomb_forces` (the truth model of today)."""
    rho = jnp.array([[40.0, 0.3, -0.2], [0.0, 0.0, 0.0], [-30.0, 0.1, 0.4]])
    q = jnp.array([3.5e-6, -3.5e-6, 1.8e-6])
    radii = jnp.array([1.0, 1.2, 0.8])
    layout = es.single_sphere_layout(radii)
    c = es.craft_capacitance(rho, layout, KC, lam)
    out = es.solve_electrostatics(rho, es.craft_potentials(c, q), layout, KC, lam)
    np.testing.assert_allclose(out.sphere_charges_C, q, rtol=1e-12)
    params = cartesian.make_params(
        jnp.full(3, 100.0), radii, debye_length_m=lam, coulomb_constant=KC
    )
    np.testing.assert_allclose(
        out.forces_N, cartesian.coulomb_forces(rho, q, params), rtol=1e-11, atol=1e-20
    )
    np.testing.assert_allclose(out.torques_Nm, 0.0, atol=1e-30)


@pytest.mark.slow
@pytest.mark.parametrize("lam", [np.inf, 80.0])
def test_forces_and_torques_are_the_gradient_of_the_co_energy(lam):
    """At fixed potentials the force is +d/drho_c of W = V^T C V / 2 (virtual work), and the
    torque about axis e is +dW/dtheta for a rotation of craft c's offsets about e."""
    positions = np.array([[12.0, 1.0, 0.5], [0.0, 0.0, 0.0], [-9.0, 2.0, -1.0]])
    craft = [boom_craft((0, 1, 0)), boom_craft((0.6, 0.0, 0.8)), [((0, 0, 0), 0.7)]]
    v = jnp.array([25e3, -30e3, 10e3])
    layout, out = solve(positions, craft, v, lam=lam)

    def co_energy(rho, offsets):
        lay = es.SphereLayout(offsets, layout.radii_m, layout.membership)
        return 0.5 * v @ es.craft_capacitance(rho, lay, KC, lam) @ v

    grad_rho = jax.grad(co_energy)(jnp.asarray(positions), layout.offsets_m)
    np.testing.assert_allclose(out.forces_N, grad_rho, rtol=1e-9, atol=1e-15)

    def rotated(theta, c, axis):
        k = jnp.asarray(axis, dtype=float)
        kx = jnp.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        rot = jnp.eye(3) + jnp.sin(theta) * kx + (1 - jnp.cos(theta)) * kx @ kx
        mask = layout.membership[:, c][:, None]
        offs = mask * (layout.offsets_m @ rot.T) + (1 - mask) * layout.offsets_m
        return co_energy(jnp.asarray(positions), offs)

    for c in range(2):
        for axis in np.eye(3):
            d_w = jax.grad(rotated)(0.0, c, axis)
            tau = float(np.asarray(out.torques_Nm[c]) @ axis)
            assert d_w == pytest.approx(tau, rel=1e-8, abs=1e-12)


@pytest.mark.slow
def test_vmap_over_potentials_and_positions():
    layout = es.sphere_layout([boom_craft(), boom_craft(), [((0, 0, 0), 1.0)]])
    rho = jnp.array([[40.0, 0, 0], [0.0, 0, 0], [-30.0, 0, 0]])
    vs = jnp.array([[30e3, -30e3, 30e3], [10e3, -20e3, 5e3]])
    offsets = jnp.array([0.0, 1.0])

    def f(v, dx):
        return es.solve_electrostatics(rho.at[0, 0].add(dx), v, layout, KC, 300.0).forces_N

    batched = jax.jit(jax.vmap(f))(vs, offsets)
    for b in range(2):
        np.testing.assert_allclose(batched[b], f(vs[b], offsets[b]), rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize(
    ("craft", "message"),
    [
        ([[]], "at least one sphere"),
        ([[((0, 0, 0), 0.0)]], "radius_m must be > 0"),
        ([[((0, 0, float("nan")), 1.0)]], "offset_m"),
        ([[((0, 0, 0), 1.0), ((0.5, 0, 0), 0.3)]], "centre inside"),
    ],
)
def test_bad_layouts_are_errors(craft, message):
    with pytest.raises(ValueError, match=message):
        es.sphere_layout(craft)


@pytest.mark.slow
@pytest.mark.parametrize("n", [1, 3, 9, 16, 17, 30])
def test_spd_solve(n):
    """The unrolled Cholesky (n <= 16) and the LAPACK one agree with numpy; NaN, not a wrong
    answer, for a matrix that is not positive definite."""
    rng = np.random.default_rng(n)
    a = rng.normal(size=(n, n))
    a = a @ a.T + n * np.eye(n)
    b = rng.normal(size=(n, 2))
    np.testing.assert_allclose(
        es.spd_solve(jnp.asarray(a), jnp.asarray(b)), np.linalg.solve(a, b), rtol=1e-12, atol=1e-14
    )
    indefinite = np.eye(n)
    indefinite[0, 0] = -1.0
    assert np.isnan(np.asarray(es.spd_solve(jnp.asarray(indefinite), jnp.ones(n)))).any()
