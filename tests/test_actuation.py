"""Potential actuation (models/actuation.py): the quasi-static emitter model against an
independent stiff solve (scipy Radau) of the full charge ODE written here in numpy, brentq
balances, the design-notes power figure, and the ideal charge actuation of today."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from msm_reference import KC, msm, oml_current, root
from scipy import constants as sc
from scipy.integrate import solve_ivp

from coulomb_formation.models import actuation as act
from coulomb_formation.models import cartesian
from coulomb_formation.physics import electrostatics as es
from coulomb_formation.physics import plasma as pl

STORM = dict(n_e=1e6, t_e=5e3, n_i=1e6, t_i=10e3)
REL = 1e-8  # scipy.constants is CODATA 2022, the package CODATA 2018 (~1e-9 apart)
actuate = eqx.filter_jit(act.actuate)


def storm():
    return pl.make_plasma(1e6, 5e3, 1e6, 10e3)


def boom_craft():
    return [((0.0, 0.0, 0.0), 1.0), ((0.0, 1.5, 0.0), 0.5), ((0.0, -1.5, 0.0), 0.5)]


@pytest.mark.slow
def test_two_metre_sphere_held_at_40_kV():
    """+40 kV on a 2 m sphere in the storm plasma with a 5 mA emitter: held, the emitter
    supplies the 0.857 mA the sphere collects, 34.3 W; the plasma's own time constant
    C / |dI/dV| = 4 pi eps0 R / (e n_e A sqrt(kT_e/2 pi m_e) / T_e) = 11.67 ms."""
    layout = es.single_sphere_layout(jnp.array([2.0]))
    c = 4 * np.pi * sc.epsilon_0 * 2.0
    a = act.make_actuation("potential", max_current_A=5e-3)
    out = actuate(jnp.zeros((1, 3)), jnp.array([c * 4e4]), layout, KC, jnp.inf, a, storm(), 0.0)
    assert float(out.potential_V[0]) == pytest.approx(4e4, rel=1e-12)
    i_ref = -oml_current(4e4, 2.0, **STORM)
    assert float(out.emitter_current_A[0]) == pytest.approx(i_ref, rel=REL)
    assert float(out.emitter_current_A[0]) == pytest.approx(0.857e-3, rel=1e-3)
    assert float(out.power_W[0]) == pytest.approx(34.3, rel=1e-3)
    assert not bool(out.saturated[0])
    g = (oml_current(4e4 - 1.0, 2.0, **STORM) - oml_current(4e4 + 1.0, 2.0, **STORM)) / 2.0
    tau = act.environment_time_constant(
        out.capacitance_F, out.potential_V, layout.radii_m, layout.membership, storm(), 0.0
    )
    assert float(tau[0]) == pytest.approx(c / g, rel=1e-6)
    assert float(tau[0]) == pytest.approx(11.67e-3, rel=1e-3)


@pytest.mark.slow
def test_saturated_emitter_balances_the_plasma_and_no_emitter_floats():
    """A 1 m sphere asked for +30 kV with a 100 uA emitter: it needs 212 uA, so the emitter
    saturates at +100 uA and the craft sits where I_env(V) = -100 uA (brentq); with no emitter
    it floats at the eclipse floating potential whatever it is asked."""
    layout = es.single_sphere_layout(jnp.array([1.0]))
    c = 4 * np.pi * sc.epsilon_0
    rho = jnp.zeros((1, 3))

    def asked_30_kV(max_current_A):
        action = act.make_actuation("potential", max_current_A=max_current_A)
        return actuate(rho, jnp.array([c * 3e4]), layout, KC, jnp.inf, action, storm(), 0.0)

    sat = asked_30_kV(1e-4)
    v_ref = root(lambda v: oml_current(v, 1.0, **STORM) + 1e-4)
    assert float(sat.potential_V[0]) == pytest.approx(v_ref, rel=REL)
    assert 0 < v_ref < 3e4
    assert bool(sat.saturated[0])
    assert float(sat.emitter_current_A[0]) == 1e-4
    assert float(sat.environment_current_A[0]) == pytest.approx(-1e-4, rel=1e-9)
    off = asked_30_kV(0.0)
    assert float(off.potential_V[0]) == pytest.approx(
        root(lambda v: oml_current(v, 1.0, **STORM)), rel=REL
    )
    assert float(off.emitter_current_A[0]) == 0.0
    assert float(off.power_W[0]) == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("lam", [np.inf, 200.0])
def test_held_potentials_reproduce_the_ideal_charges(lam):
    """One sphere per craft, emitters strong enough, no potential limit: the potential commands
    C^-1 Q_law are held and the craft carry exactly Q_law, so the forces are the point-charge
    truth model's (models/cartesian.py). With V_max the commands are clipped and Q = C V."""
    rho = jnp.array([[40.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-30.0, 0.0, 0.0]])
    q_law = jnp.array([3.541e-6, -3.541e-6, 1.842e-6])
    layout = es.single_sphere_layout(jnp.ones(3))
    params = cartesian.make_params(jnp.full(3, 100.0), debye_length_m=lam, coulomb_constant=KC)
    ideal = actuate(rho, q_law, layout, KC, lam, act.make_actuation("charge"), storm(), 1.0)
    held = actuate(
        rho,
        q_law,
        layout,
        KC,
        lam,
        act.make_actuation("potential", max_current_A=5e-3),
        storm(),
        1.0,
    )
    for out in (ideal, held):
        np.testing.assert_allclose(out.sphere_charges_C, q_law, rtol=1e-12)
        np.testing.assert_allclose(
            out.forces_N, cartesian.coulomb_forces(rho, q_law, params), rtol=1e-11
        )
    np.testing.assert_allclose(held.potential_V, ideal.potential_V, rtol=1e-12)
    if lam == np.inf:  # docs/physics.md#coulomb: the neighbours add (-0.56, +1.35, -0.61) kV
        induced = np.asarray(ideal.potential_V) - KC * np.asarray(q_law) / 1.0
        np.testing.assert_allclose(induced, [-559.1, 1347.5, -606.2], atol=0.1)
    np.testing.assert_allclose(held.emitter_current_A, ideal.emitter_current_A, rtol=1e-12)
    clipped = actuate(
        rho,
        q_law,
        layout,
        KC,
        lam,
        act.make_actuation("potential", 5e-3, max_potential_V=2e4),
        storm(),
        1.0,
    )
    v = np.clip(np.asarray(ideal.potential_V), -2e4, 2e4)
    np.testing.assert_allclose(clipped.potential_V, v, rtol=1e-12)
    np.testing.assert_allclose(
        clipped.craft_charges_C, np.asarray(clipped.capacitance_F) @ v, rtol=1e-12
    )
    assert np.all(np.abs(np.asarray(clipped.craft_charges_C)) <= np.abs(np.asarray(q_law)))


# --- the quasi-static model against the stiff charge ODE ----------------------------------------

POSITIONS = np.array([[40.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-30.0, 0.0, 0.0]])
CRAFT = [boom_craft(), [((0.0, 0.0, 0.0), 1.0)], boom_craft()]
SUNLIT = np.array([1.0, 0.0, 0.0])
I_MAX = np.array([1e-4, 5e-3, 0.0])  # craft 1 saturates above ~9 kV, craft 3 has no emitter
TAU_LOOP = 1e-3
T_END = 20.0


def ramp(t, t0, t1, v0, v1, xp=np):
    """Cosine ramp from v0 at t0 to v1 at t1, constant outside."""
    s = xp.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return v0 + (v1 - v0) * 0.5 * (1 - xp.cos(np.pi * s))


def command(t, xp=np):
    """Commanded potentials (V): craft 1 up to +30 kV, held, down to -10 kV; craft 2 a sine;
    craft 3 asked for +20 kV (it has no emitter)."""
    v1 = xp.where(t < 14.0, ramp(t, 1.0, 9.0, 0.0, 3e4, xp), ramp(t, 14.0, 18.0, 3e4, -1e4, xp))
    v2 = -2e4 * xp.sin(2 * np.pi * t / T_END)
    return xp.stack([v1, v2, 2e4 + 0.0 * t])


def reference_solution(ts):
    """dQ/dt = I_emit + I_env(C^-1 Q), I_emit = clip(C_cc (V_cmd - V)/tau - I_env, +-I_max),
    integrated with Radau from the quasi-static state at t = 0; returns V and I_emit at ts."""
    _, _, _, cap = msm(POSITIONS, CRAFT, np.zeros(3))
    cinv = np.linalg.inv(cap)
    radii = [[r for _, r in c] for c in CRAFT]

    def env(v):
        return np.array(
            [
                sum(oml_current(v[c], r, **STORM, sunlit=SUNLIT[c]) for r in radii[c])
                for c in range(3)
            ]
        )

    def emit(t, q):
        v = cinv @ q
        i_env = env(v)
        demand = np.diag(cap) * (command(t) - v) / TAU_LOOP - i_env
        return np.clip(demand, -I_MAX, I_MAX), i_env

    def rhs(t, q):
        i_emit, i_env = emit(t, q)
        return i_emit + i_env

    # the quasi-static start: craft 1 and 2 at their commands (0 V: holdable), craft 3 floating
    v0 = command(0.0).astype(float)
    v0[2] = root(lambda v: sum(oml_current(v, r, **STORM) for r in radii[2]))
    sol = solve_ivp(
        rhs,
        (0.0, T_END),
        cap @ v0,
        method="Radau",
        t_eval=ts,
        rtol=1e-10,
        atol=1e-19,
        max_step=0.05,
    )
    assert sol.success
    v = cinv @ sol.y
    i_emit = np.stack([emit(t, sol.y[:, k])[0] for k, t in enumerate(ts)], axis=1)
    return v, i_emit


@pytest.mark.slow
def test_quasi_static_model_matches_the_stiff_charge_ode():
    ts = np.linspace(0.0, T_END, 401)
    v_ref, i_ref = reference_solution(ts)

    layout = es.sphere_layout(CRAFT)
    cap = es.craft_capacitance(jnp.asarray(POSITIONS), layout, KC, jnp.inf)
    plasma = storm()

    def quasi_static(t):
        return act.quasi_static_potentials(
            command(t, jnp),
            layout.radii_m,
            layout.membership,
            plasma,
            jnp.asarray(SUNLIT),
            jnp.asarray(I_MAX),
        )

    qs = jax.jit(jax.vmap(quasi_static))(ts)
    rates = jax.jit(jax.vmap(jax.jacfwd(lambda t: quasi_static(t).potential_V)))(jnp.asarray(ts))
    validity = jax.jit(
        jax.vmap(
            lambda s, r: act.quasi_static_validity(
                s,
                r,
                layout.radii_m,
                layout.membership,
                plasma,
                jnp.asarray(SUNLIT),
                jnp.asarray(I_MAX),
                TAU_LOOP,
                cap,
            )
        )
    )(qs, rates)
    v_qs = np.asarray(qs.potential_V).T
    err = np.abs(v_qs - v_ref)
    lag = np.asarray(validity.lag_V).T

    # craft 1 saturates (commands above ~9 kV), craft 2 never, craft 3 always (no emitter)
    sat = np.asarray(qs.saturated).T
    assert sat[0].any() and not sat[0].all() and not sat[1].any() and sat[2].all()
    v_sat = root(lambda v: sum(oml_current(v, r, **STORM, sunlit=1.0) for _, r in CRAFT[0]) + 1e-4)
    np.testing.assert_allclose(v_qs[0][sat[0]], v_sat, rtol=REL)

    # The quasi-static model is within its own lag estimate tau_eff |(C dV/dt)_c| / C_cc: the
    # estimate's maxima (15.6, 6.3, 62 V) match the real lags (15.6, 6.3, 60 V) and it is
    # small (< 0.5 % of the potentials). Pointwise the real lag decays over tau_eff after a rate
    # change (0.19 s for the floating craft 3), so the bound is the estimate's maximum over the
    # last second.
    assert lag.max() < 100.0
    window = int(round(1.0 / (ts[1] - ts[0])))
    recent = np.stack([lag[:, max(0, k - window) : k + 1].max(axis=1) for k in range(len(ts))], 1)
    # Where the emitter runs out of headroom (|I_env| + tracking current > I_max: about to
    # saturate) the real loop saturates a little before the quasi-static model does: there the
    # lag may exceed the estimate (7.3 V against 5.4 V for craft 1 entering saturation at 9 kV)
    headroom = np.asarray(validity.headroom_A).T
    flagged = (headroom < 0) & ~sat
    near = np.stack([flagged[:, max(0, k - window) : k + 1].any(axis=1) for k in range(len(ts))], 1)
    bound = 1.05 * recent + 1e-6 * np.abs(v_ref) + 1e-3
    assert np.all((err <= bound) | near)
    assert np.all(err <= 1.5 * bound)
    assert near[0].any() and not near[1].any()
    np.testing.assert_allclose(err.max(axis=1), lag.max(axis=1), rtol=0.05)
    # the emitter currents agree where the loop is not saturating or leaving saturation
    i_qs = np.asarray(qs.emitter_current_A).T
    steady = (ts > 10.0) & (ts < 14.0)
    np.testing.assert_allclose(i_qs[0][steady], i_ref[0][steady], rtol=1e-6)
    # craft 2 follows its sine: the loop's current is -I_env plus the charging current C dV/dt,
    # and its lag e shifts I_env by -g e (g = -dI_env/dV); the neighbours' lags, changing,
    # add C_cd de_d/dt (~1e-9 A); the run starts without lag (t = 0)
    charging = np.asarray(validity.charging_current_A).T
    scale = np.abs(i_ref[1]).max()
    assert np.abs(i_qs[1] - i_ref[1]).max() > 5e-3 * scale  # C dV/dt = 0.7 uA matters
    g = np.asarray(
        jax.vmap(
            lambda v: pl.craft_conductance(
                v, layout.radii_m, layout.membership, plasma, jnp.asarray(SUNLIT)
            )
        )(qs.potential_V)
    ).T
    later = ts > 0.0
    np.testing.assert_array_less(
        np.abs(i_qs[1] + charging[1] - i_ref[1])[later],
        (1.1 * g[1] * lag[1] + 1e-3 * np.abs(charging[1]) + 2e-5 * scale)[later],
    )
    # following the command takes little current next to the emitters' limits
    assert np.all(np.asarray(validity.headroom_A)[:, 1] > 0)


def test_bad_actuation_settings_are_errors():
    with pytest.raises(ValueError, match="kind"):
        act.make_actuation("voltage")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_current_A"):
        act.make_actuation("potential", max_current_A=-1e-3)
    with pytest.raises(ValueError, match="loop_time_constant_s"):
        act.make_actuation("potential", loop_time_constant_s=0.0)
    layout = es.single_sphere_layout(jnp.ones(1))
    with pytest.raises(ValueError, match="needs a plasma"):
        actuate(
            jnp.zeros((1, 3)),
            jnp.zeros(1),
            layout,
            KC,
            jnp.inf,
            act.make_actuation("potential", 1e-3),
        )


@pytest.mark.slow
def test_forces_are_differentiable_through_saturation():
    """d(force)/d(law charges) through the potential commands, the held and the saturated
    branches (craft 1 saturates at 100 uA) agrees with central differences; and it vmaps.
    (The differences and the single values are of the jitted force: one compilation, not
    op-by-op dispatch.)"""
    layout = es.single_sphere_layout(jnp.ones(3))
    rho = jnp.array([[40.0, 0, 0], [0.0, 0, 0], [-30.0, 0, 0]])
    a = act.make_actuation("potential", 1e-4, 4e4)
    q = jnp.array([3.5e-6, -3.5e-6, 1.8e-6])

    def force(q):
        return act.actuate(rho, q, layout, KC, 525.0, a, storm(), 1.0).forces_N[0, 0]

    one = jax.jit(force)
    state = actuate(rho, q, layout, KC, 525.0, a, storm(), 1.0)
    assert np.asarray(state.saturated).tolist() == [True, False, False]
    grad = np.asarray(jax.jit(jax.grad(force))(q))
    h = 1e-12
    fd = [(one(q.at[i].add(h)) - one(q.at[i].add(-h))) / (2 * h) for i in range(3)]
    np.testing.assert_allclose(grad, fd, rtol=1e-6)
    batch = jax.jit(jax.vmap(force))(jnp.stack([q, 0.5 * q]))
    np.testing.assert_allclose(batch, [one(q), one(0.5 * q)], rtol=1e-12)
