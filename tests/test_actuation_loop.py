"""Realistic actuation inside the truth model's loop (docs/actuation.md), against independent
numpy references (tests/msm_reference.py: the multi-sphere solve, the OML currents, brentq):

- craft without emitters float where the plasma currents balance, in sunlight and in eclipse,
  in an open-loop run;
- a short closed-loop ``keeping-storm-booms`` run through ``coulomb run``: potentials, commands,
  charges, sphere charges, forces, torques, currents and power at every sample, summary.json's
  power and energy, the figures;
- the quasi-static emitter model against the full stiff charge dynamics in the closed loop
  (scipy Radau, the law in the loop);
- a campaign that disperses the plasma's electron temperature.
"""

import json
import math
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr
from msm_reference import msm, msm_arrays, oml_current, root
from scipy.integrate import solve_ivp

from coulomb_formation.campaign import open_campaign, run_campaign
from coulomb_formation.cli import app
from coulomb_formation.constants import EARTH_RADIUS_M
from coulomb_formation.models import cartesian
from coulomb_formation.models.conversions import length_accelerations_to_craft
from coulomb_formation.scenario import load_scenario, read_scenario_data, validate_scenario
from coulomb_formation.simulation import assemble, simulate

PROTONS = dict(n_e=1e6, t_e=5e3, n_i=1e6, t_i=1e4, m_i_amu=1.007276467)
W = 7.2921159e-5
#: The [plasma] table of PROTONS with equinox eclipses.
STORM_PLASMA = {
    "electron_density_m3": 1e6,
    "electron_temperature_eV": 5e3,
    "ion_density_m3": 1e6,
    "ion_temperature_eV": 1e4,
    "ion_mass_amu": 1.007276467,
    "sunlight": "equinox",
}


def _spheres(sc):
    if sc.formation.spheres:
        return [[(s.offset_m, s.radius_m) for s in sc.formation.spheres]] * sc.n_craft
    return [[((0.0, 0.0, 0.0), sc.formation.radius_m)]] * sc.n_craft


def load_scenario_from(ds):
    """The scenario a result was made with (its complete TOML in the attributes)."""
    return validate_scenario(tomllib.loads(ds.attrs["scenario_toml"]))


def _env_current(v, spheres, sunlit):
    """Net plasma current into a craft at potential v (its spheres all at v), A."""
    return sum(oml_current(v, r, **PROTONS, sunlit=sunlit) for _, r in spheres)


def _shadow(ds, sun_angle_rad=0.0):
    """(time, craft) True in the Earth's cylindrical shadow: the Sun in the orbit plane, fixed
    inertially, at sun_angle_rad from Hill +x at t = 0 (docs/physics.md#plasma)."""
    t = ds.time.values
    pos = ds.position.transpose("time", "craft", "axis").values
    r_c = (3.986004418e14 / W**2) ** (1 / 3)
    phase = sun_angle_rad - W * t
    s = np.stack([np.cos(phase), np.sin(phase), np.zeros_like(t)], -1)[:, None, :]
    p = pos.copy()
    p[..., 0] += r_c
    along = np.sum(p * s, -1)
    return (along < 0) & (np.linalg.norm(p - along[..., None] * s, axis=-1) < EARTH_RADIUS_M)


# --- floating craft -------------------------------------------------------------------------------


@pytest.mark.slow
def test_craft_without_emitters_float_where_the_currents_balance():
    """Two 1 m craft 200 m apart, no emitters, storm plasma (protons), equinox eclipses, 24 h:
    at every sample each floats at the root of its net current (brentq), -12.911 kV in the
    Earth's shadow and +2.006 V in sunlight, whatever its law commands; the shadow is the
    cylinder of docs/physics.md#plasma evaluated here from the positions."""
    data = {
        "name": "float",
        "duration_h": 24.0,
        "output_dt_s": 1200.0,
        "formation": {"model": "cartesian", "radius_m": 1.0, "max_potential_V": 3e4},
        "craft": [{"position_m": [0.0, 100.0, 0.0]}, {"position_m": [0.0, -100.0, 0.0]}],
        "controller": {"name": "constant-charge", "charges_C": [2e-6, -2e-6]},
        "actuation": {"kind": "potential", "max_current_A": 0.0},
        "plasma": STORM_PLASMA,
    }
    ds = simulate(validate_scenario(data))
    pos = ds.position.transpose("time", "craft", "axis").values
    shadow = _shadow(ds)
    assert 2 <= shadow[:, 0].sum() <= 4  # 69.4 min around 11.97 h, sampled every 20 min
    np.testing.assert_array_equal(ds.sunlit.values, (~shadow).astype(float))
    v_sun = root(lambda v: _env_current(v, [(0, 1.0)], 1.0))
    v_dark = root(lambda v: _env_current(v, [(0, 1.0)], 0.0))
    assert v_dark == pytest.approx(-12.911e3, rel=1e-4) and v_sun == pytest.approx(2.006, rel=1e-3)
    expected = np.where(shadow, v_dark, v_sun)
    np.testing.assert_allclose(ds.potential.values, expected, rtol=1e-9)
    assert np.all(ds.emitter_current.values == 0) and np.all(ds.power.values == 0)
    assert ds.saturated.values.all()
    # the floating charges are C V with the pair's mutual capacitance (msm_reference)
    for k in (0, int(np.argmax(shadow[:, 0]))):
        _, _, _, cap = msm(
            pos[k],
            [[((0, 0, 0), 1.0)]] * 2,
            ds.potential.values[k],
            lam=load_scenario_from(ds).physics.debye_length_m,
        )
        np.testing.assert_allclose(ds.charge.values[k], cap @ ds.potential.values[k], rtol=1e-9)
    # the commands were what the law asked for, through the same capacitance (not held)
    np.testing.assert_allclose(
        ds.law_charge.values, np.broadcast_to([2e-6, -2e-6], ds.law_charge.shape), rtol=1e-15
    )


# --- a saturated emitter and the eclipse, against the charge dynamics -----------------------------


@pytest.mark.slow
def test_saturated_emitter_and_eclipse_against_the_charge_dynamics():
    """Two 2 m craft 1 km apart, 0.5 mA emitters, storm plasma (protons), the run starting in
    the middle of an eclipse (Sun at pi: local midnight), the law asking for +-1e-5 C (+-44.8 kV,
    clipped to +-40 kV). Craft 1 would need 0.857 mA to hold +40 kV: its emitter saturates at
    +0.5 mA and it sits where the currents balance, short of its command (its charge lags the
    law's). Craft 2 holds -40 kV; the emitter's current changes by the photoelectron current
    j_ph0 pi R^2 when it leaves the shadow. Checked sample by sample against the OML currents
    and brentq, and at the start against a Radau integration of the charge dynamics
    dQ/dt = I_emit + I_env(C^-1 Q) with the emitters' local loop (docs/physics.md#actuation)."""
    i_max, radius = 5e-4, 2.0
    data = {
        "name": "emitters",
        "duration_h": 1.5,
        "output_dt_s": 300.0,
        "formation": {"model": "cartesian", "radius_m": radius, "max_potential_V": 4e4},
        "craft": [{"position_m": [0.0, 500.0, 0.0]}, {"position_m": [0.0, -500.0, 0.0]}],
        "controller": {"name": "constant-charge", "charges_C": [1e-5, -1e-5]},
        "actuation": {"kind": "potential", "max_current_A": i_max},
        "plasma": {**STORM_PLASMA, "sun_angle_rad": math.pi},
    }
    sc = validate_scenario(data)
    ds = simulate(sc)
    spheres, lam, kc = _spheres(sc), sc.physics.debye_length_m, sc.physics.coulomb_constant
    shadow = _shadow(ds, math.pi)
    dark = shadow[:, 0]
    assert dark[0] and not dark[-1] and 3 <= dark.sum() <= 8  # 69.4 min centred at t = 0
    np.testing.assert_array_equal(ds.sunlit.values, (~shadow).astype(float))
    v, i_emit = ds.potential.values, ds.emitter_current.values
    pos = ds.position.transpose("time", "craft", "axis").values
    for k in range(ds.sizes["time"]):
        lit = float(not dark[k])
        # craft 1: saturated at +I_max, at the root of I_max + I_env(V)
        v_b = root(lambda x, lit=lit: i_max + _env_current(x, spheres[0], lit))
        assert 2e4 < v_b < 4e4
        # (1e-8: the reference's scipy m_e is CODATA 2022, the library's CODATA 2018, 1.4e-9
        # relative apart, docs/physics.md#constants)
        np.testing.assert_allclose(v[k, 0], v_b, rtol=1e-8)
        assert i_emit[k, 0] == pytest.approx(i_max, rel=1e-12) and ds.saturated.values[k, 0]
        # craft 2: held at its command, the emitter cancelling the plasma
        assert v[k, 1] == pytest.approx(-4e4, rel=1e-12) and not ds.saturated.values[k, 1]
        np.testing.assert_allclose(i_emit[k, 1], -_env_current(-4e4, spheres[1], lit), rtol=1e-8)
        np.testing.assert_allclose(ds.power.values[k], np.abs(v[k] * i_emit[k]), rtol=1e-12)
        _, _, _, cap = msm(pos[k], spheres, v[k], kc=kc, lam=lam)
        np.testing.assert_allclose(ds.charge.values[k], cap @ v[k], rtol=1e-10)
        v_cmd = np.clip(np.linalg.solve(cap, [1e-5, -1e-5]), -4e4, 4e4)
        np.testing.assert_allclose(ds.commanded_potential.values[k], v_cmd, rtol=1e-10)
    # the saturated craft's charge lags the law's: C V_b, not 1e-5 C
    assert (ds.charge.values[:, 0] < 0.8e-5).all()
    # leaving the shadow, the held craft's emitter takes over the photoelectrons, -j_ph0 pi R^2
    k_sun = int(np.argmin(dark))
    np.testing.assert_allclose(
        i_emit[k_sun, 1] - i_emit[0, 1], -2e-5 * np.pi * radius**2, rtol=1e-9
    )
    assert ds.power.values[0, 0] == pytest.approx(v[0, 0] * i_max, rel=1e-12)

    # the charge dynamics from uncharged craft at the start's positions (Radau, numpy currents)
    tau = 1e-3
    _, cap = msm_arrays(pos[0], spheres, kc=kc, lam=lam)
    v_cmd = np.clip(np.linalg.solve(cap, [1e-5, -1e-5]), -4e4, 4e4)

    def currents(q):
        volts = np.linalg.solve(cap, q)
        i_env = np.array([_env_current(volts[c], spheres[c], 0.0) for c in range(2)])
        emit = np.clip(np.diag(cap) * (v_cmd - volts) / tau - i_env, -i_max, i_max)
        return volts, emit, i_env

    def rhs(_, q):
        _, emit, i_env = currents(q)
        return emit + i_env

    ts = np.linspace(0.0, 0.5, 501)
    ode = solve_ivp(rhs, (0, 0.5), np.zeros(2), "Radau", t_eval=ts, rtol=1e-11, atol=1e-18)
    assert ode.success
    v_end, emit_end, _ = currents(ode.y[:, -1])
    np.testing.assert_allclose(v_end, v[0], rtol=1e-7, atol=1e-3)
    assert emit_end[0] == i_max
    v1 = np.array([np.linalg.solve(cap, q)[0] for q in ode.y.T])
    assert np.all(np.diff(v1) >= -1e-9)  # it charges up monotonically to the balance
    # at most I_max flows in: by t = 0.5 C_11 V_b / I_max it is at most half way
    t_half = 0.5 * cap[0, 0] * v[0, 0] / i_max
    assert np.interp(t_half, ts, v1) <= 0.5 * v[0, 0]
    # an unsaturated local loop would be at 90 % after tau ln 10 = 2.3 ms; the limited
    # current takes several times longer
    t_90 = ts[np.argmax(v1 >= 0.9 * v[0, 0])]
    assert t_90 > 3 * tau * math.log(10), t_90


# --- a closed-loop run through the CLI ------------------------------------------------------------


@pytest.fixture(scope="module")
def booms_run(tmp_path_factory, runner):
    """``coulomb run keeping-storm-booms`` for 6 minutes (7.5 s outputs: 49 samples, the count
    the quasi-static test's window has, so that the loop's outputs compile once for both)."""
    out = tmp_path_factory.mktemp("booms")
    args = ["run", "keeping-storm-booms", "--out", str(out)]
    args += ["--set", "duration_h=0.1", "--set", "output_dt_s=7.5"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    ds = xr.load_dataset(out / "result.nc", engine="h5netcdf")
    return out, ds, json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_closed_loop_samples_match_the_numpy_multi_sphere_solve(booms_run):
    """At every sample: V_cmd = clip(C^-1 Q_law, +-40 kV) with C the formation's capacitance
    (numpy MSM at the sample's positions), the emitters hold it (V = V_cmd), the sphere charges,
    forces and torques are the MSM's at V, the craft charges C V, the emitter current the
    negative of the OML currents of the craft's spheres, the power |V I_emit|."""
    _, ds, _ = booms_run
    sc = load_scenario_from(ds)
    spheres, lam, kc = _spheres(sc), sc.physics.debye_length_m, sc.physics.coulomb_constant
    pos = ds.position.transpose("time", "craft", "axis").values
    assert ds.sphere_charge.dims == ("time", "sphere") and ds.sizes["sphere"] == 9
    np.testing.assert_array_equal(ds.sphere_craft.values, [1, 1, 1, 2, 2, 2, 3, 3, 3])
    for k in range(ds.sizes["time"]):
        v = ds.potential.values[k]
        q, forces, torques, cap = msm(pos[k], spheres, v, kc=kc, lam=lam)
        v_cmd = np.clip(np.linalg.solve(cap, ds.law_charge.values[k]), -4e4, 4e4)
        np.testing.assert_allclose(ds.commanded_potential.values[k], v_cmd, rtol=1e-10)
        np.testing.assert_allclose(v, v_cmd, rtol=1e-12)
        np.testing.assert_allclose(ds.sphere_charge.values[k], np.concatenate(q), rtol=1e-10)
        np.testing.assert_allclose(ds.charge.values[k], cap @ v, rtol=1e-10)
        np.testing.assert_allclose(
            ds.torque.transpose("time", "craft", "axis").values[k], torques, rtol=1e-8,
            atol=1e-9 * np.abs(torques).max(),
        )  # fmt: skip
        i_emit = [-_env_current(v[c], spheres[c], ds.sunlit.values[k, c]) for c in range(3)]
        np.testing.assert_allclose(ds.emitter_current.values[k], i_emit, rtol=1e-8)
        np.testing.assert_allclose(ds.power.values[k], np.abs(v * np.asarray(i_emit)), rtol=1e-8)
    assert np.abs(ds.potential.values).max() <= 4e4 * (1 + 1e-12)
    assert np.abs(ds.potential.values).max() > 3.9e4  # the start's errors ask for the limit
    # the law is told the formation's potential limit, so its commands are never clipped and
    # the realised craft charges are the law's, even with the potentials at the limit
    np.testing.assert_allclose(ds.charge.values, ds.law_charge.values, rtol=1e-9)
    assert not ds.saturated.values.any()
    assert np.abs(ds.emitter_current.values).max() < 5e-3
    assert (ds.quasi_static_lag.values < 5.0).all() and (ds.emitter_headroom.values > 0).all()


@pytest.mark.slow
def test_pair_forces_of_multi_sphere_craft_sum_to_the_craft_forces(booms_run):
    """F12, F13, F23 of a multi-sphere run are the craft pairs' forces along the lines between
    their centres; their resultant on each craft is the MSM force along those lines (the booms
    add a small part off the lines, which the pair forces leave out)."""
    _, ds, _ = booms_run
    sc = load_scenario_from(ds)
    spheres, lam, kc = _spheres(sc), sc.physics.debye_length_m, sc.physics.coulomb_constant
    pos = ds.position.transpose("time", "craft", "axis").values
    for k in (0, ds.sizes["time"] - 1):
        v = ds.potential.values[k]
        f = {}
        for i, j in ((0, 1), (0, 2), (1, 2)):
            # the force on craft i from craft j alone: the MSM of all three minus that without j
            # is not additive (the charges rearrange), so use the spheres' charges of all three
            q, _, _, _ = msm(pos[k], spheres, v, kc=kc, lam=lam)
            total = np.zeros(3)
            for (di, _), qi in zip(spheres[i], q[i], strict=True):
                for (dj, _), qj in zip(spheres[j], q[j], strict=True):
                    d = pos[k, i] + np.asarray(di) - pos[k, j] - np.asarray(dj)
                    r = np.linalg.norm(d)
                    total += kc * qi * qj * (1 + r / lam) * np.exp(-r / lam) / r**2 * d / r
            unit = (pos[k, i] - pos[k, j]) / np.linalg.norm(pos[k, i] - pos[k, j])
            f[(i, j)] = total @ unit
        np.testing.assert_allclose(
            [ds.F12.values[k], ds.F13.values[k], ds.F23.values[k]],
            [f[(0, 1)], f[(0, 2)], f[(1, 2)]],
            rtol=1e-10,
        )


@pytest.mark.slow
def test_summary_and_figures_report_the_power(booms_run):
    folder, ds, info = booms_run
    act = info["actuation"]
    t, p = ds.time.values, ds.power.transpose("time", "craft").values
    mean = [np.trapezoid(p[:, c], t) / (t[-1] - t[0]) for c in range(3)]
    np.testing.assert_allclose(act["mean_power_W"], mean, rtol=1e-12)
    np.testing.assert_allclose(act["energy_per_day_J"], np.asarray(mean) * 86400.0, rtol=1e-12)
    np.testing.assert_allclose(act["peak_power_W"], p.max(axis=0), rtol=1e-12)
    np.testing.assert_allclose(
        act["peak_abs_potential_V"], np.abs(ds.potential.values).max(axis=0), rtol=1e-12
    )
    assert act["max_current_A"] == [5e-3] * 3 and act["kind"] == "potential"
    assert act["saturated_fraction"] == [0.0] * 3
    assert ds.power.attrs["units"] == "W" and ds.emitter_current.attrs["units"] == "A"
    assert ds.potential.attrs["units"] == "V" and ds.torque.attrs["units"] == "N m"
    for name in ("fig7_potentials.png", "fig8_power.png"):
        assert (folder / "figures" / name).stat().st_size > 10_000


@pytest.mark.slow
def test_run_page_shows_the_actuation(booms_run):
    """The interactive page plots the run's own potentials and its power and currents."""
    from coulomb_formation.reporting.html import run_page

    _, ds, info = booms_run
    text = run_page(ds, summary=info)
    assert "the potentials the run recorded" in text
    for name in ("power (W)", "emitter_current (mA)", "quasi_static_lag (V)"):
        assert name in text, name


# --- the quasi-static model against the stiff charge dynamics, in the closed loop ----------------


@pytest.mark.slow
def test_quasi_static_closed_loop_matches_the_stiff_charge_dynamics(booms_run):
    """keeping-storm-booms 5 min after its start (`booms_run`'s state then; errors of 1 m and
    0.1 rad: the potentials move fast) for 20 s, twice: the library's quasi-static loop, and the
    full charge dynamics dQ/dt = I_emit + I_env(V), V = C^-1 Q, with the emitters' local loop
    I_emit = clip(C_cc (V_cmd - V)/tau - I_env, +-I_max), tau = 1 ms, the plasma currents and
    the multi-sphere forces all in numpy (msm_reference), integrated with Radau; the law is the
    same. The potentials agree within the quasi-static model's own lag estimate and the
    trajectories to far below a micrometre.

    (Every jitted callable is called with t as np.float64, never a Python float: a weakly typed
    t is another signature and would compile the law and the field a second time; the outputs
    are compiled once, for as many samples as booms_run has (its compilation is reused), and
    give the reference's starting charges too.)"""
    _, booms, _ = booms_run
    sc = load_scenario_from(booms)
    a = assemble(sc)
    loop = a.loop
    spheres, lam, kc = _spheres(sc), sc.physics.debye_length_m, sc.physics.coulomb_constant
    tau, i_max, v_max = 1e-3, 5e-3, 4e4
    p = loop.plant_params()
    law = jax.jit(lambda t, y: loop.charges(t, y))
    qs_field = jax.jit(lambda t, y: loop(t, y))

    @jax.jit
    def accelerations(t, y, forces):  # gravity, frame, disturbance: the truth model's
        acc = cartesian.accelerations_from_forces(y, forces, p)
        return acc + length_accelerations_to_craft(y, loop.disturbance(t))

    def mechanics(t, y, forces):
        return np.concatenate([y[:, 3:], np.asarray(accelerations(np.float64(t), y, forces))], 1)

    def stiff(t, state):
        y, q_craft = state[:18].reshape(3, 6), state[18:]
        solve, cap = msm_arrays(y[:, :3], spheres, kc=kc, lam=lam)
        v = np.linalg.solve(cap, q_craft)
        q_law = np.asarray(law(np.float64(t), jnp.asarray(y)))
        v_cmd = np.clip(np.linalg.solve(cap, q_law), -v_max, v_max)
        i_env = np.array([_env_current(v[c], spheres[c], 1.0) for c in range(3)])
        i_emit = np.clip(np.diag(cap) * (v_cmd - v) / tau - i_env, -i_max, i_max)
        return np.concatenate([mechanics(t, y, solve(v)[1]).ravel(), i_emit + i_env])

    # the vectorised reference is the loop-by-loop one
    y0 = np.asarray(a.x0)
    solve0, cap0 = msm_arrays(y0[:, :3], spheres, kc=kc, lam=lam)
    q_loops, f_loops, _, cap_loops = msm(y0[:, :3], spheres, [3e4, -1e4, 2e4], kc=kc, lam=lam)
    np.testing.assert_allclose(cap0, cap_loops, rtol=1e-12)
    np.testing.assert_allclose(solve0([3e4, -1e4, 2e4])[0], np.concatenate(q_loops), rtol=1e-12)
    np.testing.assert_allclose(solve0([3e4, -1e4, 2e4])[1], f_loops, rtol=1e-10)

    def qs_rhs(t, y):
        return np.asarray(qs_field(np.float64(t), jnp.asarray(y.reshape(3, 6)))).ravel()

    # from the state at 5 min (the line still converging, the potentials moving; at t = 0 the
    # law's allocation switches at every evaluation: z z' = 0 there), booms_run's sample then
    # (any state 5 min in will do: both integrations below start from the same one)
    last = booms.sel(time=300.0)
    ts = np.linspace(300.0, 320.0, booms.sizes["time"])
    y_start = np.concatenate(
        [last[name].transpose("craft", "axis").values for name in ("position", "velocity")], 1
    )
    span = (ts[0], ts[-1])
    qs = solve_ivp(qs_rhs, span, y_start.ravel(), "DOP853", t_eval=ts, rtol=1e-12, atol=1e-14)
    ys_qs = qs.y.T.reshape(-1, 3, 6)
    np.testing.assert_array_equal(ys_qs[0], y_start)
    outs = loop.outputs(jnp.asarray(ts), jnp.asarray(ys_qs))
    state0 = np.concatenate([y_start.ravel(), np.asarray(outs.charges[0])])
    scale = np.concatenate([np.full(18, 1e-12), np.full(3, 1e-16)])
    ref = solve_ivp(stiff, span, state0, method="Radau", t_eval=ts, rtol=1e-10, atol=scale)
    assert ref.success
    ys_ref = ref.y[:18].T.reshape(-1, 3, 6)
    assert np.abs(ys_ref[:, :, :3] - ys_qs[:, :, :3]).max() < 1e-7
    v_qs = np.asarray(outs.actuation["potential"])
    lag = np.asarray(outs.actuation["quasi_static_lag"])
    v_ref = np.stack(
        [np.linalg.solve(msm_arrays(y[:, :3], spheres, kc=kc, lam=lam)[1], q) for y, q in
         zip(ys_ref, ref.y[18:].T, strict=True)]
    )  # fmt: skip
    err = np.abs(v_ref - v_qs)[1:]  # the start is on the quasi-static state
    assert lag.max() > 0.05  # the potentials do move: there is a lag to find
    # the real lag follows the estimate (measured: 0.0023, 0.090, 0.098 V against estimates of
    # 0.0023, 0.106, 0.116 V; the trajectories within 2.3e-9 m)
    assert np.all(err <= 1.2 * lag[1:] + 1e-3 + 1e-9 * np.abs(v_qs[1:]))
    assert err.max() >= 0.5 * lag[1:].max()
    assert np.abs(v_qs).max() > 2e4


# --- a campaign dispersing the plasma ------------------------------------------------------------


@pytest.mark.slow
def test_campaign_disperses_the_electron_temperature(tmp_path):
    """A tiny campaign of the open-loop storm formation (constant charges, 0.3 mA emitters that
    saturate on the positive craft) with T_e ~ U(3, 7) keV: each run's Debye length, currents
    and potentials are those of its own T_e (the same scenario assembled with that value)."""
    data = read_scenario_data("keeping-storm")
    data.update(duration_h=0.5, output_dt_s=300.0, disturbance={"kind": "none"})
    data["controller"] = {"name": "constant-charge", "charges_C": [3e-6, -3e-6, 2e-6]}
    data["actuation"]["max_current_A"] = 3e-4
    # a given step: the stable one needs the field's Jacobian compiled (the checks below are at
    # the first sample, which no step changes)
    data["campaign"] = {**data.get("campaign", {}), "dt_s": 30.0}
    key = "plasma.electron_temperature_eV"
    data["dispersions"] = {key: {"dist": "uniform", "low": 3e3, "high": 7e3}}
    sc = validate_scenario(data)
    store = run_campaign(sc, 3, tmp_path / "t.zarr", seed=1, batch_size=3)
    ds = open_campaign(store).load()
    assert set(ds.status.values) == {"ok"}
    t_e = ds[key].values
    assert len(set(t_e)) == 3 and t_e.min() >= 3e3 and t_e.max() < 7e3
    for name in ("potential", "emitter_current", "power", "saturated", "quasi_static_lag"):
        assert ds[name].dims == ("run", "time", "craft"), name
    from coulomb_formation.campaign.plan import with_value

    for r in range(3):
        one = assemble(with_value(sc, key, float(t_e[r])))
        assert one.scenario.physics.debye_length_m == pytest.approx(
            math.sqrt(8.8541878128e-12 * t_e[r] / 1e6 / 1.602176634e-19), rel=1e-12
        )
        first = one.loop.outputs(jnp.asarray(one.ts[:1]), one.x0[None])
        for name in ("potential", "emitter_current", "saturated"):
            np.testing.assert_allclose(
                ds[name].values[r, 0], np.asarray(first.actuation[name][0]), rtol=1e-12
            )
    assert ds.saturated.values[:, 0, 0].all()  # +13 kV on a 2 m sphere needs more than 0.3 mA
    assert np.ptp(ds.potential.values[:, 0, 0]) > 100.0  # the saturated potential follows T_e


@pytest.mark.slow
def test_campaign_store_of_multi_sphere_craft(tmp_path):
    """A store of body + boom craft (9 spheres): the ``sphere`` coordinates have no run axis and
    are written once, at creation; a batch's region writes the sphere charges (a prototype
    batch, no solve: a full booms campaign compiles for minutes)."""
    from coulomb_formation.campaign.plan import Plan
    from coulomb_formation.campaign.store import _prototype, create_store, write_batch

    # a given step: the stable one is found from the field's Jacobian (compiled: minutes)
    sc = load_scenario(
        "keeping-storm-booms", ["duration_h=0.1", "output_dt_s=60", "campaign.dt_s=10"]
    )
    plan = Plan(sc, 2)  # without its batch program
    path = tmp_path / "booms.zarr"
    create_store(path, plan, 0, 3)
    proto = _prototype(plan)
    charges = np.arange(1.0, 10.0) * 1e-7
    outputs = proto.solution.outputs
    act = dict(outputs.actuation)
    act["sphere_charge"] = np.broadcast_to(charges, act["sphere_charge"].shape).copy()
    solution = proto.solution._replace(outputs=outputs._replace(actuation=act))
    res = proto._replace(runs=np.array([2]), solution=solution, status=np.array(["ok"], object))
    write_batch(path, plan, res, 3, 1)
    ds = open_campaign(path).load()
    np.testing.assert_array_equal(ds.sphere_craft.values, [1, 1, 1, 2, 2, 2, 3, 3, 3])
    assert ds.sphere_charge.dims == ("run", "time", "sphere")
    np.testing.assert_array_equal(ds.sphere_charge.values[2, 0], charges)
    assert np.isnan(ds.sphere_charge.values[:2]).all() and list(ds.status.values[1:]) == [
        "pending",
        "ok",
    ]
