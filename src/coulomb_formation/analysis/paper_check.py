"""The seed paper's own numbers, checked: its eta, its printed products and forces.

The paper's printed values (Shi et al. 2017, abstract and Section 3) are quoted in `PAPER` as its
claims; every check computes what the project's models make of them (docs/physics.md#paper-errors):

- `eta_comparison`: the printed eta counts the cross term l12' l23 + l12 l23' twice
  (docs/physics.md#e4); along a run, how far it is from the Lagrangian's.
- `static_check`: the printed final products at the printed 40 m / 30 m line are no static
  equilibrium (docs/physics.md#e11) and their forces are not the printed ones
  (docs/physics.md#e12); the static family there, its minimum-norm and min-max-charge members.
- `products_check`: realizability, charges and sphere potentials of a product triple.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax.numpy as jnp
import numpy as np
import xarray as xr

from coulomb_formation.analysis.equilibrium import (
    Equilibrium,
    equilibrium,
    product_family,
    static_state,
)
from coulomb_formation.constants import COULOMB_CONSTANT_PAPER, PAPER_PRINTED_MEAN_MOTION
from coulomb_formation.control import allocation
from coulomb_formation.models import collinear
from coulomb_formation.physics.coulomb import coulomb_force, sphere_potential
from coulomb_formation.scenario import Scenario
from coulomb_formation.simulation import assemble

#: The paper's printed values (Shi et al. 2017, abstract and Section 3), quoted as its claims.
PAPER: dict[str, Any] = {
    "settling_h": 8.0,  # "after about 8 h" lengths and angles converge
    "l12_m": 40.0,
    "l23_m": 30.0,
    "Q_uC2": (-21.13, 33.24, -18.72),  # Q12, Q13, Q23
    "force_N": 6.098e-5,  # "F12, F13, F23 all converge to 6.098e-5 N"
    "mean_motion": PAPER_PRINTED_MEAN_MOTION,
    "coulomb_constant": COULOMB_CONSTANT_PAPER,
}

UC2 = 1e-12


def eta_printed(x: np.ndarray) -> np.ndarray:
    """The paper's printed eta = 2 (l12 l12' + l12' l23 + l12 l23' + l23 l23') / L2.

    It counts the cross term twice (docs/physics.md#e4); `collinear.eta` is the Lagrangian's.
    """
    l12, l23, l12d, l23d = x[2], x[3], x[6], x[7]
    return (
        2
        * (l12 * l12d + l12d * l23 + l12 * l23d + l23 * l23d)
        / collinear.line_inertia_factor(l12, l23)
    )


@dataclass(frozen=True)
class EtaComparison:
    """The printed against the Lagrangian eta along a run (1/s)."""

    max_abs_diff: float
    t_max_diff_s: float
    max_abs_eta_lagrangian: float
    max_abs_eta_printed: float
    rel_diff_at_max: float
    final_abs_diff: float
    final_abs_eta_lagrangian: float


def eta_series(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    """(Lagrangian, printed) eta (1/s) at every sample of a run's reduced states:
    `collinear.eta` and `eta_printed`."""
    x = np.stack([ds[n].values for n in collinear.STATE_NAMES])
    return np.asarray(collinear.eta(x)), eta_printed(x)


def eta_comparison(ds: xr.Dataset) -> EtaComparison:
    """The printed (`eta_printed`) against the Lagrangian eta (`collinear.eta`) along the
    reduced states of a run's Dataset (`eta_series`)."""
    lag, pr = eta_series(ds)
    diff = np.abs(pr - lag)
    i = int(np.nanargmax(diff))
    return EtaComparison(
        max_abs_diff=float(diff[i]),
        t_max_diff_s=float(ds["time"].values[i]),
        max_abs_eta_lagrangian=float(np.nanmax(np.abs(lag))),
        max_abs_eta_printed=float(np.nanmax(np.abs(pr))),
        rel_diff_at_max=float(diff[i] / max(abs(lag[i]), 1e-300)),
        final_abs_diff=float(diff[-1]),
        final_abs_eta_lagrangian=float(abs(lag[-1])),
    )


@dataclass(frozen=True)
class StaticCheck:
    """The paper's final products against the static radial family at its 40 m / 30 m line.

    residual_m_s2: the length accelerations the paper's triple leaves there (l12'', l23'');
    gravity_gradient_m_s2: what the charges must supply; paper_*: realizability, charges,
    potentials (by sphere radius, m), forces (with the scenario's k_c, and with the paper's) of
    the paper's triple; family_base, family_direction: u(Q13) = base + Q13 direction (C^2);
    same_Q13, min_max: the family members with the paper's Q13 and of least max |q_i|;
    min_norm_products: the minimum-norm member (the pseudo-inverse's choice).
    """

    residual_m_s2: list[float]
    gravity_gradient_m_s2: list[float]
    paper_realizable: bool
    paper_charges_C: list[float]
    paper_potentials_V: dict[float, list[float]]
    paper_forces_N: list[float]
    paper_forces_kc_paper_N: list[float]
    family_base: list[float]
    family_direction: list[float]
    same_Q13: Equilibrium
    min_max: Equilibrium
    min_norm_products: list[float]
    min_norm_realizable: bool
    minmax_potentials_V: dict[float, list[float]]
    radius_m: float


def _potentials(q, radii_m, sc: Scenario) -> dict[float, list[float]]:
    lam, kc = sc.physics.debye_length_m, sc.physics.coulomb_constant
    return {r: np.asarray(sphere_potential(q, r, lam, kc)).tolist() for r in sorted(radii_m)}


def static_check(sc: Scenario, radii_m: tuple[float, ...] = ()) -> StaticCheck:
    """`StaticCheck` with the parameters of ``sc`` (the paper's scenario); potentials on
    spheres of ``sc``'s radius and of ``radii_m``."""
    params = assemble(sc).collinear_params
    l12, l23 = PAPER["l12_m"], PAPER["l23_m"]
    x = static_state("radial", l12, l23)
    u_paper = np.asarray(PAPER["Q_uC2"]) * UC2
    acc = np.asarray(collinear.acceleration(jnp.asarray(x), jnp.asarray(u_paper), params))
    f = np.asarray(collinear.drift(jnp.asarray(x), params))
    g = np.asarray(collinear.control_matrix(jnp.asarray(x), params))
    u_min_norm, _ = allocation.product_family(jnp.asarray(g[2:]), jnp.asarray(-f[2:]))
    fam = product_family(x, params)
    radius = sc.formation.radius_m
    radii = {float(radius), *(float(r) for r in radii_m)}
    same_q13 = equilibrium(l12, l23, params, Q13=float(u_paper[1]), radius_m=radius)
    minmax = equilibrium(l12, l23, params, radius_m=radius)
    dist = np.array([l12, l12 + l23, l23])
    kc, lam = sc.physics.coulomb_constant, sc.physics.debye_length_m
    q_paper = np.asarray(allocation.charges_from_products(u_paper))
    return StaticCheck(
        residual_m_s2=acc[2:].tolist(),
        gravity_gradient_m_s2=(-f[2:]).tolist(),
        paper_realizable=bool(allocation.is_realizable(u_paper)),
        paper_charges_C=q_paper.tolist(),
        paper_potentials_V=_potentials(q_paper, radii, sc),
        paper_forces_N=np.asarray(coulomb_force(u_paper, dist, kc, lam)).tolist(),
        paper_forces_kc_paper_N=np.asarray(
            coulomb_force(u_paper, dist, PAPER["coulomb_constant"], np.inf)
        ).tolist(),
        family_base=fam.base.tolist(),
        family_direction=fam.direction.tolist(),
        same_Q13=same_q13,
        min_max=minmax,
        min_norm_products=np.asarray(u_min_norm).tolist(),
        min_norm_realizable=bool(allocation.is_realizable(u_min_norm)),
        minmax_potentials_V=_potentials(minmax.charges, radii, sc),
        radius_m=radius,
    )


@dataclass(frozen=True)
class ProductsCheck:
    """Realizability, charges (C) and sphere potentials (V, by radius in m) of a product triple."""

    realizable: bool
    charges_C: list[float]
    potentials_V: dict[float, list[float]]


def products_check(u: list[float], sc: Scenario, radii_m: tuple[float, ...] = ()) -> ProductsCheck:
    """`ProductsCheck` of the products ``u`` (C^2) with ``sc``'s Debye length and k_c, on spheres
    of ``sc``'s radius and of ``radii_m``."""
    u_arr = np.asarray(u, dtype=float)
    q = np.asarray(allocation.charges_from_products(u_arr))
    radii = {float(sc.formation.radius_m), *(float(r) for r in radii_m)}
    return ProductsCheck(
        realizable=bool(allocation.is_realizable(u_arr)),
        charges_C=q.tolist(),
        potentials_V=_potentials(q, radii, sc),
    )
