"""The flying controllers: ``smc-realizable`` and ``formation-keeping`` on the reduced model,
and ``keeping`` on the truth model (the middle craft kept on the line).

The ``keeping`` scenario's targets (issue: last 6 h |psi| <= 0.01, |theta| <= 0.02 rad,
|l - l_d| <= 0.5 m; charges realizable and within the 40 kV limit at every sample).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coulomb_formation.constants import EPSILON_0
from coulomb_formation.scenario import load_scenario, read_scenario_data, validate_scenario
from coulomb_formation.simulation import assemble, simulate

TRUTH = ["formation.model=cartesian"]

Q_MAX = 4 * np.pi * EPSILON_0 * 2.0 * 40e3


def _last_hours(ds, hours):
    return ds.where(ds.time >= float(ds.time[-1]) - hours * 3600.0, drop=True)


@pytest.fixture(scope="module")
def keeping_truth_run():
    return simulate(load_scenario("keeping", TRUTH))


@pytest.mark.slow
@pytest.mark.parametrize("run", ["keeping_run", "keeping_truth_run"])
def test_keeping_meets_targets(run, request):
    ds = request.getfixturevalue(run)
    assert float(ds.time[-1]) == 96 * 3600.0
    last = _last_hours(ds, 6)
    assert float(np.abs(last.psi).max()) <= 0.01
    assert float(np.abs(last.theta).max()) <= 0.02
    assert float(np.abs(last.l12 - 40).max()) <= 0.5
    assert float(np.abs(last.l23 - 30).max()) <= 0.5
    q = np.stack([ds.q1, ds.q2, ds.q3])
    assert np.isfinite(q).all()
    assert bool(ds.realizable.all())
    assert np.abs(q).max() <= Q_MAX * (1 + 1e-9)
    # the products in the file are those of the applied charges
    np.testing.assert_allclose(ds.Q12, ds.q1 * ds.q2, rtol=1e-12)
    np.testing.assert_allclose(ds.Q23, ds.q2 * ds.q3, rtol=1e-12)


@pytest.mark.slow
def test_keeping_damps_both_angles(keeping_run):
    """Libration amplitude at the start vs. the last 6 h: both angles really go down."""
    ds = keeping_run
    first = ds.where(ds.time <= 12 * 3600.0, drop=True)
    last = _last_hours(ds, 6)
    for name in ("theta", "psi"):
        assert float(np.abs(last[name]).max()) < 0.15 * float(np.abs(first[name]).max()), name


@pytest.mark.slow
def test_paper_smc_leaves_angles_librating(paper_run):
    """The paper's law cannot move theta: after 24 h theta still librates at ~0.1 rad (the
    session's ``coulomb run paper``, conftest.py)."""
    ds = paper_run[1]
    assert float(ds.time[-1]) == 24 * 3600.0
    assert float(np.abs(ds.theta.where(ds.time >= 18 * 3600.0)).max()) > 0.09


@pytest.mark.slow
def test_in_plane_mode_is_damped_by_size_control():
    """Linearised closed loop at the target: the in-plane libration pair gets damping
    ~ kappa_psi W / 2 (psi'' = -3 W^2 psi - kappa_psi W psi'), while the out-of-plane pair stays
    at +-2i W to first order (its damping is of second order, docs/formation-keeping.md)."""
    data = read_scenario_data("keeping")
    data["disturbance"] = {"kind": "none"}
    sc = validate_scenario(data)
    loop = assemble(sc).loop
    x_eq = jnp.array([0.0, 0.0, 40.0, 30.0, 0.0, 0.0, 0.0, 0.0])
    jac = np.asarray(jax.jit(jax.jacfwd(lambda x: loop(0.0, x)))(x_eq))
    w = sc.orbit.mean_motion
    eig = np.linalg.eigvals(jac) / w
    # in-plane pair: eigenvalues of [[0, 1], [-3, -kappa_psi]] in units of W
    kappa = loop.context.settings["kappa_psi"]
    expected = np.roots([1.0, float(kappa), 3.0])
    for lam in expected:
        assert np.min(np.abs(eig - lam)) < 0.05, (lam, eig)
    out_of_plane = eig[np.argsort(np.abs(eig - 2j))[:1]]
    assert abs(out_of_plane[0] - 2j) < 1e-3
    assert np.all(eig.real < 1e-9)  # nothing unstable


@pytest.mark.slow
def test_smc_realizable_is_realizable_and_bounded():
    overrides = [
        "controller.name=smc-realizable",
        "duration_h=12",
        "controller.disturbance_known=false",
        "controller.c=2e-3",
        "controller.xi=4e-6",
        "controller.delta=3e-5",
    ]
    ds = simulate(load_scenario("keeping", overrides))
    q = np.stack([ds.q1, ds.q2, ds.q3])
    assert bool(ds.realizable.all()) and np.isfinite(q).all()
    assert np.abs(q).max() <= Q_MAX * (1 + 1e-9)
    last = _last_hours(ds, 2)
    assert float(np.abs(last.l12 - 40).max()) < 0.1
    assert float(np.abs(last.l23 - 30).max()) < 0.1


@pytest.mark.slow
def test_keeping_truth_model_middle_craft_stays_near_the_line(keeping_truth_run):
    """On the truth model craft 2 stays within 0.5 m of the line 1-3 for the whole 96 h (it is
    pushed off during the compressive stretch, 82-95 h, by up to ~0.1 m); without the Coriolis
    damping (middle_damping = 0) it leaves the line (and the formation is lost after 90 h)."""
    assert float(keeping_truth_run.middle_offset.max()) < 0.5
    undamped = simulate(
        load_scenario("keeping", TRUTH + ["controller.middle_damping=0", "duration_h=90"])
    )
    assert float(undamped.middle_offset[-1]) > 2.0  # 3.2 m at 90 h, growing


def test_stiffening_weight_is_the_switch_outside_its_boundary_layer():
    """w = (1 + tanh(z z' / (band z^2))) / 2: 1 / 0 where |z'| is well above band |z| (z z' > 0 /
    < 0), 1/2 at z' = 0, and the switch z z' > 0 itself with band 0 or z = 0."""
    from coulomb_formation.control.formation_keeping import stiffening_weight

    band = 0.1 * 7.29e-5
    z = jnp.asarray([1e-3, 1e-3, -1e-3, -1e-3, 1e-3, 1e-3, 0.0])
    z_dot = band * jnp.asarray([30.0, -30.0, 30.0, -30.0, 0.0, 0.5, 1.0]) * 1e-3
    w = np.asarray(stiffening_weight(z, z_dot, band))
    np.testing.assert_allclose(w[:4], [1.0, 0.0, 0.0, 1.0], atol=1e-12)
    assert w[4] == 0.5
    np.testing.assert_allclose(w[5], 0.5 * (1 + np.tanh(0.5)), rtol=1e-12)
    assert w[6] == 0.0
    np.testing.assert_array_equal(
        np.asarray(stiffening_weight(z, z_dot, 0.0)), (np.asarray(z * z_dot) > 0).astype(float)
    )


@pytest.mark.slow
def test_the_out_of_plane_switch_no_longer_chatters():
    """Run 179 of the truth-model campaign of benchmarks/truth_steps.py (seed 0), at the safe
    integrator's tolerances: with the switch alone (middle_switch_band = 0) its sliding mode at
    80-84 h costs the run 19 386 steps, with the boundary layer 13 579 (measured); the run keeps
    the middle craft on the line either way (docs/formation-keeping.md#sliding-mode)."""
    run = TRUTH + [
        "initial.l12=41.20140324797853",
        "initial.theta=0.09523090489476571",
        "solver.method=dopri8",
        "solver.rtol=1e-9",
        "solver.atol=1e-11",
    ]
    smooth = simulate(load_scenario("keeping", run))
    switched = simulate(load_scenario("keeping", run + ["controller.middle_switch_band=0"]))
    assert smooth.attrs["solver_steps"] < 0.8 * switched.attrs["solver_steps"]
    for ds in (smooth, switched):
        assert ds.attrs["status"] == "completed"
        assert float(ds.middle_offset.max()) < 0.05
        last = _last_hours(ds, 6)
        assert float(np.abs(last.l12 - 40).max()) <= 0.5
        assert float(np.abs(last.psi).max()) <= 0.01


def test_middle_offset_components():
    """y, z: the offset on the in-plane normal (-sin psi, cos psi, 0) and on the out-of-plane
    normal (sin th cos psi, sin th sin psi, cos th) of the line; rates by central differences."""
    from coulomb_formation.control.formation_keeping import middle_offset_components
    from coulomb_formation.models.conversions import (
        cartesian_to_reduced,
        middle_craft_offset_state,
    )

    rng = np.random.default_rng(3)
    y = rng.normal(size=(3, 6)) * np.array([30, 30, 30, 1e-2, 1e-2, 1e-2])

    def components(yy):
        x = np.asarray(cartesian_to_reduced(jnp.asarray(yy)))
        th, ps = x[0], x[1]
        e_y = np.array([-np.sin(ps), np.cos(ps), 0.0])
        e_z = np.array([np.sin(th) * np.cos(ps), np.sin(th) * np.sin(ps), np.cos(th)])
        r = np.asarray(middle_craft_offset_state(jnp.asarray(yy)))[:3]
        return np.array([r @ e_y, r @ e_z])

    x = cartesian_to_reduced(jnp.asarray(y))
    got = np.asarray(middle_offset_components(x, middle_craft_offset_state(jnp.asarray(y))))
    np.testing.assert_allclose(got[:2], components(y), rtol=1e-12)
    r = np.asarray(middle_craft_offset_state(jnp.asarray(y)))[:3]
    assert np.hypot(*got[:2]) == pytest.approx(np.linalg.norm(r), rel=1e-12)  # r is in the plane
    h = 1e-2
    pos, vel = y[:, :3], y[:, 3:]
    fd = (
        components(np.concatenate([pos + h * vel, vel], 1))
        - components(np.concatenate([pos - h * vel, vel], 1))
    ) / (2 * h)
    np.testing.assert_allclose(got[2:], fd, rtol=1e-6, atol=1e-12)
