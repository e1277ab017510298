"""Controllers that fly: realizable, bounded charges (``smc-realizable``), and libration damping
through the formation's size (``formation-keeping``). Design and stability argument:
docs/formation-keeping.md.

Both command the two length accelerations with a boundary-layer sliding surface per length,

    s = c e + e_dot,   l''_cmd = -c e_dot - xi s / (|s| + delta)          (paper Eq. 17-19)

and turn them into craft charges with `allocation.allocate_charges`: the realizable member of the
product family that keeps the largest |q_i| / q_max smallest, scaled down (and flagged) when even
that exceeds a sphere's potential limit.

``formation-keeping`` tracks, instead of fixed lengths, lengths scaled by a function of the
attitude state (the Coulomb analogue of tether reeling for libration control):

    l_ref = l_d exp(phi / 2),  phi = kappa_psi psi + kappa_theta F(A) theta theta' / (W A^2)

with A^2 = theta^2 + theta'^2 / (2 W)^2 the out-of-plane libration amplitude and
F(A) = A^n / (A^n + A_off^n) (see `size_exponent`). Then
eta = d ln L2/dt ~ phi', which enters psi'' = ... - eta (psi' + W) as an in-plane damping torque
(-kappa_psi W psi') and theta'' = ... - eta theta' as a zero-mean parametric damping of the
out-of-plane libration (theta theta' oscillates at twice the libration frequency). Averaged,
dA/dt = -kappa_theta W F(A) A: the fade that returns the lengths to their targets also ends the
damping, so A settles near A_off (0.76 A_off at 96 h from 0.1 rad; below A_off A ~ t^(-1/16)),
not at zero (docs/formation-keeping.md, "What that leaves of theta").
"""

import jax
import jax.numpy as jnp
import pydantic

from coulomb_formation.control.allocation import allocate_charges, middle_stiffness_row
from coulomb_formation.control.registry import ControlContext, register_controller
from coulomb_formation.models.collinear import control_matrix, drift


class LengthLoopSettings(pydantic.BaseModel):
    """Sliding-surface gains of the two length loops (l12, l23)."""

    model_config = pydantic.ConfigDict(extra="forbid")

    c: float = pydantic.Field(default=0.01, gt=0, description="surface slope, 1/s")
    xi: float = pydantic.Field(default=0.001, gt=0, description="switching gain, m/s^2")
    delta: float = pydantic.Field(default=0.005, gt=0, description="boundary layer, m/s")
    disturbance_known: bool = pydantic.Field(
        default=True, description="feed the disturbance model forward (d_hat = d)"
    )
    middle_frequency_min: float = pydantic.Field(
        default=2.0,
        ge=0,
        description="least transverse frequency of the middle craft on its tethers, in units of W",
    )
    middle_damping: float = pydantic.Field(
        default=5.0,
        ge=0,
        description="G: l12 - l23 reference shift per in-plane offset of the middle craft "
        "(truth model; Coriolis damping 2 W G)",
    )
    middle_switch_band: float = pydantic.Field(
        default=0.1,
        ge=0,
        description="boundary layer of the out-of-plane stiffness switch: the stiffest member's "
        "weight goes from 0 to 1 over |z'| < band W |z| (truth model; 0: the switch on z z' > 0)",
        json_schema_extra={"tunable": False},  # a regularisation of the law, not a gain
    )


class FormationKeepingSettings(LengthLoopSettings):
    """Length loops sized for a 40 kV / 2 m sphere budget, plus the libration-damping gains."""

    c: float = pydantic.Field(default=2e-3, gt=0, description="surface slope, 1/s")
    xi: float = pydantic.Field(default=4e-6, gt=0, description="switching gain, m/s^2")
    delta: float = pydantic.Field(default=3e-5, gt=0, description="boundary layer, m/s")
    disturbance_known: bool = pydantic.Field(
        default=False, description="feed the disturbance model forward (d_hat = d)"
    )
    kappa_psi: float = pydantic.Field(default=1.5, ge=0, description="in-plane damping gain")
    kappa_theta: float = pydantic.Field(
        default=0.3, ge=0, description="largest out-of-plane size modulation, ln L2"
    )
    amplitude_off: float = pydantic.Field(
        default=0.012, gt=0, description="libration amplitude below which the modulation fades, rad"
    )
    fade_exponent: float = pydantic.Field(
        default=16.0, ge=2, description="n: modulation ~ (A / A_off)^n below A_off"
    )
    modulation_floor: float = pydantic.Field(
        default=0.0,
        ge=0,
        le=1,
        description="f: the out-of-plane modulation fades to f kappa_theta, not to 0 "
        "(0: today's law)",
    )


def middle_offset_components(x, middle_offset):
    """(y, z, y', z'): craft 2's offset from the line 1-3 in plane and out of plane, and rates.

    With b = (cos th cos psi, cos th sin psi, -sin th) the line (models/conversions.py), the
    in-plane normal is e_y = z_hat x b / |z_hat x b| = (-sin psi, cos psi, 0) and the out-of-plane
    one e_z = b x e_y = (sin th cos psi, sin th sin psi, cos th); y = r . e_y, z = r . e_z, and
    the rates are their time derivatives (the basis turning with theta', psi', by jax.jvp).
    """
    r, r_dot = middle_offset[:3], middle_offset[3:]

    def basis(angles):
        th, ps = angles[0], angles[1]
        zero = jnp.zeros_like(th)
        e_y = jnp.stack([-jnp.sin(ps), jnp.cos(ps), zero])
        e_z = jnp.stack([jnp.sin(th) * jnp.cos(ps), jnp.sin(th) * jnp.sin(ps), jnp.cos(th)])
        return jnp.stack([e_y, e_z])

    def project(basis_rows, v):  # basis_rows @ v, written out: no matrix product in the law
        return basis_rows[:, 0] * v[0] + basis_rows[:, 1] * v[1] + basis_rows[:, 2] * v[2]

    e, e_dot = jax.jvp(basis, (x[:2],), (x[4:6],))
    return jnp.concatenate([project(e, r), project(e, r_dot) + project(e_dot, r)])


def stiffening_weight(z, z_dot, rate_band):
    """The stiffest member's weight in the allocation (`min_max_charge_member`'s ``stiffen``):
    w = (1 + tanh(z z' / (rate_band z^2))) / 2, the switch "stiffest while |z| grows" (1 where
    z z' > 0, else 0) smoothed over |z'| < rate_band |z| (rate_band in 1/s; 0: the switch).

    The switch alone has a sliding mode (docs/formation-keeping.md#sliding-mode): where the
    usual member is unstable out of plane it holds z' = 0 by switching at every solver step. The
    boundary layer, like the length loops' xi s / (|s| + delta), replaces that chattering by a
    member of intermediate stiffness, where one is within the limits.
    """
    grows = z * z_dot
    scale = rate_band * z**2
    smooth = 0.5 + 0.5 * jnp.tanh(grows / jnp.where(scale > 0, scale, 1.0))
    return jnp.where(scale > 0, smooth, (grows > 0).astype(float))


def length_loop_charges(t, x, ctx: ControlContext, l_ref, l_ref_dot):
    """Charges for the sliding-surface length loops tracking (l_ref, l_ref_dot).

    On the truth model (``ctx.middle_offset`` given) the middle craft is kept near the line
    (docs/formation-keeping.md, "The middle craft on the truth model"). In plane, relative to
    the line point it would sit at, craft 2 obeys y'' = -K y - 2 W v (Hill-frame Coriolis, v its
    velocity along the line toward craft 3, which is l12' at fixed l13); shifting the references
    by +-G y (l12 up, l23 down) makes v = G y' and y'' = -K y - 2 W G y': damping, with no
    stiffness added. Out of plane z'' = -(W^2 + K) z has no such lever: the transverse stiffness
    K of the chosen charges is modulated instead, largest within the limits while |z| grows
    (z z' > 0). With K0 the usual member's stiffness, E = z'^2/2 + (W^2 + K0) z^2/2 has
    dE/dt = -(K - K0) z z' + K0' z^2/2: the switching term is <= 0, the K0' term (K0 follows the
    demand) is not, and E is indefinite when K0 < -W^2. It is a heuristic parametric damping (of
    the action E / sqrt(W^2 + K0) where K0 varies slowly), backed by the measurements of
    docs/formation-keeping.md, "The middle craft on the truth model".
    """
    st = ctx.settings
    stiffen = False
    if ctx.middle_offset is not None:
        y, z, y_dot, z_dot = middle_offset_components(x, ctx.middle_offset)
        shift = st["middle_damping"] * jnp.stack([y, -y])
        l_ref = l_ref + shift
        l_ref_dot = l_ref_dot + st["middle_damping"] * jnp.stack([y_dot, -y_dot])
        stiffen = stiffening_weight(z, z_dot, st["middle_switch_band"] * ctx.params.mean_motion)
    e = x[2:4] - l_ref
    e_dot = x[6:8] - l_ref_dot
    s = st["c"] * e + e_dot
    a_cmd = -st["c"] * e_dot - st["xi"] * s / (jnp.abs(s) + st["delta"])
    d_hat = jnp.where(st["disturbance_known"], ctx.disturbance(t)[2:], 0.0)
    b = a_cmd - drift(x, ctx.params)[2:] - d_hat
    g_lengths = control_matrix(x, ctx.params)[2:]
    p = ctx.params
    row = middle_stiffness_row(x[2], x[3], p.coulomb_constant, p.mass_kg, p.debye_length_m)
    least = (st["middle_frequency_min"] * p.mean_motion) ** 2
    return allocate_charges(
        g_lengths,
        b,
        ctx.charge_limit_C,
        prefer_tension=True,
        stiffness_row=row,
        min_stiffness=least,
        stiffen=stiffen,
        potential=ctx.potential_limit,
    ).charges


@register_controller(
    "smc-realizable",
    LengthLoopSettings,
    "the paper's sliding surface on the lengths, realizable charges within the limits",
    output="charges",
)
def smc_realizable(t, x, ctx: ControlContext):
    """The paper's length sliding surfaces with realizable, bounded charge allocation."""
    zero = jnp.zeros(2)
    return length_loop_charges(t, x, ctx, ctx.target[2:], zero)


#: The floor term's sigma uses A^2 + (FLOOR_SMOOTHING A_off)^2 for A^2: bounded and smooth at
#: A = 0 (sigma alone is 0/0 there), the same as sigma for A >> 1e-3 A_off.
FLOOR_SMOOTHING = 1e-3


def size_exponent(x, settings, mean_motion):
    """phi(x) = kappa_psi psi + kappa_theta F_f(A) sigma, with L2_ref = L2_d e^phi.

    sigma = theta theta' / (W A^2) in [-1, 1] oscillates as sin(4 W t + ...) for a libration of
    amplitude A (A^2 = theta^2 + theta'^2 / (2 W)^2), and F_f(A) = F + f (1 - F),
    F = A^n / (A^n + A_off^n), fades the out-of-plane modulation below A_off to the floor f
    (``modulation_floor``; f = 0, the default, is the law without a floor, to the last bit:
    docs/formation-keeping.md, "The modulation floor and the tuner").
    """
    theta, psi, theta_dot = x[0], x[1], x[4]
    w = mean_motion
    n = settings["fade_exponent"]
    a_off = settings["amplitude_off"]
    amp_sq = theta**2 + (theta_dot / (2 * w)) ** 2
    fade_den = amp_sq ** (n / 2) + a_off**n
    oscillation = theta * theta_dot / w * amp_sq ** (n / 2 - 1) / fade_den  # F(A) sigma
    # f (1 - F) sigma = f theta theta' / (W A^2) A_off^n / (A^n + A_off^n)
    smooth_sq = amp_sq + (FLOOR_SMOOTHING * a_off) ** 2
    floor = settings["modulation_floor"] * theta * theta_dot / w / smooth_sq * a_off**n / fade_den
    return settings["kappa_psi"] * psi + settings["kappa_theta"] * (oscillation + floor)


@register_controller(
    "formation-keeping",
    FormationKeepingSettings,
    "length loops plus libration damping through the formation's size",
    output="charges",
)
def formation_keeping(t, x, ctx: ControlContext):
    """Track l_d exp(phi(x)/2): lengths to target, theta damped to about amplitude_off, psi to
    a few mrad (the out-of-plane damping fades with F(A); docs/formation-keeping.md)."""
    w = ctx.params.mean_motion
    passive_rate = jnp.concatenate([x[4:], drift(x, ctx.params)])  # angles get no direct input

    def phi(state):
        return size_exponent(state, ctx.settings, w)

    phi_value, phi_rate = jax.jvp(phi, (x,), (passive_rate,))
    l_ref = ctx.target[2:] * jnp.exp(phi_value / 2)
    return length_loop_charges(t, x, ctx, l_ref, l_ref * phi_rate / 2)
