"""Faults that end a run early: their codes, the events that detect them, their messages.

A run ends at the first of (docs/errors.md):

=================  ====  ===========================================================================
kind               code  rule
=================  ====  ===========================================================================
completed          0     reached the end time
collision          1     a centre distance r_ij fell to the contact distance d_ij (`FaultLimits`)
escape             2     a centre distance rose to ``limits.max_length_m``
singularity        3     the reduced model's |theta| rose to ``limits.max_abs_theta_deg``
nonfinite          4     the state, or the vector field just after the last step, is NaN or inf
max_steps          5     the integrator used ``solver.max_steps`` steps
dt_min             6     the step size fell below ``solver.min_step_s`` (finite but stiff/singular)
solver_error       7     any other diffrax failure
controller_error   8     the user's control law raised a Python exception (traced or in a callback)
stiff              9     no longer given (stores of older versions): such runs are now re-solved
=================  ====  ===========================================================================

Collision, escape and singularity are diffrax `Event`s whose condition functions are continuous
and change sign at the fault (r_ij - d_ij, max_length - r_ij, theta_max - |theta|): the step on
which one changes sign is cut at the root (bisection on the step's dense output), so the run
stops *at* the event time and its last sample is the state there. Codes 4-7 come from diffrax's
result code (``throw=False``) and a look at the vector field after the last accepted step; code 8
from Python exceptions (`coulomb_formation.errors.ControllerError`). Everything here is traced
JAX (no Python branching on values), so a batch of runs vmaps and each run gets its own code.
"""

from __future__ import annotations

import enum
import itertools
from dataclasses import asdict, dataclass

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx


class FaultKind(enum.IntEnum):
    """Status codes of a run (0 = completed); the names are those written to summary.json."""

    COMPLETED = 0
    COLLISION = 1
    ESCAPE = 2
    SINGULARITY = 3
    NONFINITE = 4
    MAX_STEPS = 5
    DT_MIN = 6
    SOLVER_ERROR = 7
    CONTROLLER_ERROR = 8
    STIFF = 9

    @property
    def label(self) -> str:
        return self.name.lower()


def craft_pairs(n_craft: int = 3) -> list[tuple[int, int]]:
    """Craft pairs (i, j), 1-based, in the order of a model's ``pair_distances``: (1, 2), (1, 3),
    (2, 3) for three craft (itertools.combinations order, also that of Q12, Q13, Q23)."""
    return list(itertools.combinations(range(1, n_craft + 1), 2))


def pair_label(pair: tuple[int, int]) -> str:
    """ "12" for craft 1 and 2 (as in Q12, F12); "3-11" where a number has two digits."""
    i, j = pair
    return f"{i}{j}" if max(i, j) < 10 else f"{i}-{j}"


class FaultLimits(eqx.Module):
    """Fault bounds of one run (pytree leaves, so a batch may disperse them).

    contact_m: (P,) contact distance of each pair (`craft_pairs` order), m; max_length_m: escape
    bound, m; max_abs_theta_rad: |theta| bound of the reduced model, rad (inf: no such angle).
    """

    contact_m: jax.Array
    max_length_m: jax.Array
    max_abs_theta_rad: jax.Array

    @staticmethod
    def unbounded(n_pairs: int = 3) -> FaultLimits:
        """No collision, escape or singularity bound (NaN/inf and solver faults still apply)."""
        return FaultLimits(
            contact_m=jnp.full(n_pairs, -jnp.inf),
            max_length_m=jnp.asarray(jnp.inf),
            max_abs_theta_rad=jnp.asarray(jnp.inf),
        )


def fault_margins(loop, y) -> jax.Array:
    """(collision, escape, singularity) margins of state y: positive inside the limits.

    min_ij (r_ij - d_ij) (m), min_ij (max_length - r_ij) (m), theta_max - |theta| (rad).
    ``loop`` provides ``pair_distances(y) -> (P,)`` (m), ``singular_angle(y)`` (rad; a model
    without such an angle returns 0) and ``limits`` (`FaultLimits`).
    """
    lim = loop.limits
    r = loop.pair_distances(y)
    return jnp.stack(
        [
            jnp.min(r - lim.contact_m),
            jnp.min(lim.max_length_m - r),
            lim.max_abs_theta_rad - jnp.abs(loop.singular_angle(y)),
        ]
    )


def fault_event(loop) -> diffrax.Event:
    """One event for collision, escape and singularity: the least of the `fault_margins`.

    The least of continuous margins is continuous and falls through zero when the first margin
    does, so a bisection on the step's dense output finds the first fault's time; which one it
    was is the margin that is (nearly) zero there (`event_kind`). The margins mix units; only
    their signs and roots matter.
    """

    def least_margin(t, y, args, **kwargs):
        return jnp.min(fault_margins(loop, y))

    return diffrax.Event(
        least_margin,
        # flip=True: the margin falls through its root (and diffrax's stand-in for a batch
        # member without an event, t_next - t, falls too), so no sign detection is compiled
        # and no "root not contained" check trips under vmap
        root_finder=optx.Bisection(rtol=1e-12, atol=1e-9, flip=True),  # type: ignore[call-arg]
        direction=False,
    )


def event_kind(loop, y) -> jax.Array:
    """The `FaultKind` (collision, escape or singularity) whose margin is least at state y."""
    return (FaultKind.COLLISION + jnp.argmin(fault_margins(loop, y))).astype(jnp.int32)


_RESULT = diffrax.RESULTS


def _code(result) -> int:
    return int(result._value)


def status_code(sol: diffrax.Solution, kind_of_event, vector_field_finite) -> jax.Array:
    """The `FaultKind` code of a finished diffrax solve (traced; vmaps).

    kind_of_event: the `event_kind` at the end state; vector_field_finite: `vector_field_finite`.
    """
    res = sol.result._value
    failed_kind = jnp.select(
        [res == _code(_RESULT.max_steps_reached), res == _code(_RESULT.dt_min_reached)],
        [FaultKind.MAX_STEPS, FaultKind.DT_MIN],
        FaultKind.SOLVER_ERROR,
    )
    failed_kind = jnp.where(vector_field_finite, failed_kind, FaultKind.NONFINITE)
    return jnp.select(
        [res == _code(_RESULT.successful), res == _code(_RESULT.event_occurred)],
        [FaultKind.COMPLETED, kind_of_event],
        failed_kind,
    ).astype(jnp.int32)


def probe_steps(min_step_s) -> jax.Array:
    """The steps h = 10^k min_step_s, k = 0..6, s, at which `vector_field_finite` looks ahead."""
    return 10.0 ** jnp.arange(7.0) * min_step_s


def vector_field_finite(field, t_end, y_end, min_step_s) -> jax.Array:
    """True if y_end, the vector field f there and just ahead of it are all finite.

    After a failed solve the step size has collapsed at the last accepted state; a NaN or inf
    there, or where the rejected steps went (probed at the Euler points y_end + h f for
    h = 10^k min_step_s, k = 0..6), is the cause.
    """
    f0 = field(t_end, y_end)
    hs = probe_steps(min_step_s)
    # lax.map, not vmap: traced once (cheap to compile), and a callback law need not vmap
    ahead = jax.lax.map(lambda h: field(t_end + h, y_end + h * f0), hs)
    return jnp.all(jnp.isfinite(y_end)) & jnp.all(jnp.isfinite(f0)) & jnp.all(jnp.isfinite(ahead))


#: `Fault.cause` of a nonfinite fault on the truth model whose NaN is the charges of products
#: that no real charges give (`unrealizable_command`).
UNREALIZABLE_PRODUCTS = "unrealizable_products"

#: `Fault.remedy` of `UNREALIZABLE_PRODUCTS`: the registered laws that allocate real charges.
REALIZABLE_LAWS = "use smc-realizable or formation-keeping"


@dataclass(frozen=True)
class Fault:
    """Why and when a run stopped: written to summary.json (``fault``) and result.nc attributes.

    kind: a `FaultKind` label; time_s: the run's end time, s (the event time for an event);
    message: one line for a user; craft: the craft pair (i, j), 1-based, of a collision or an
    escape; pair: its label ("12"); cause: what made a fault of this kind, where it is known
    (`UNREALIZABLE_PRODUCTS`), with the way out (remedy) and the offending charge products
    (Q12, Q13, Q23), C^2.
    """

    kind: str
    time_s: float
    message: str
    craft: tuple[int, int] | None = None
    cause: str | None = None
    remedy: str | None = None
    products_C2: tuple[float, float, float] | None = None

    @property
    def pair(self) -> str | None:
        return None if self.craft is None else pair_label(self.craft)

    def as_dict(self) -> dict:
        out = asdict(self)
        if self.craft is not None:
            out["craft"] = list(self.craft)
            out["pair"] = self.pair
        if self.products_C2 is not None:
            out["products_C2"] = list(self.products_C2)
        return out


def _when(t: float) -> str:
    return f"t = {t:.6g} s ({t / 3600:.4g} h)"


def describe(
    kind: FaultKind,
    t_end: float,
    distances_m: np.ndarray,
    limits: FaultLimits,
    theta_rad: float = 0.0,
    max_steps: int | None = None,
    min_step_s: float | None = None,
    detail: str = "",
    unrealizable: np.ndarray | None = None,
    controller: str = "",
) -> Fault:
    """The `Fault` record of a run that ended with code ``kind`` at ``t_end``.

    distances_m: the pair distances at the end (`craft_pairs` order), to name the pair at fault;
    unrealizable: for a nonfinite fault, the products (C^2) of `unrealizable_command`, which
    make it a fault of cause `UNREALIZABLE_PRODUCTS`; controller: the law's name, for that
    message.
    """
    if kind == FaultKind.NONFINITE and unrealizable is not None:
        return _unrealizable_fault(t_end, np.asarray(unrealizable, dtype=float), controller)
    pairs = craft_pairs(_n_craft(len(distances_m)))
    when = _when(t_end)
    pair = None
    if kind == FaultKind.COLLISION:
        i = int(np.argmin(distances_m - np.asarray(limits.contact_m)))
        pair = pairs[i]
        msg = (
            f"collision of craft {pair[0]} and {pair[1]} at {when}: their centre distance "
            f"{distances_m[i]:.6g} m reached the contact distance "
            f"{float(limits.contact_m[i]):.6g} m (limits.min_distance_m or the sphere radii)"
        )
    elif kind == FaultKind.ESCAPE:
        i = int(np.argmax(distances_m))
        pair = pairs[i]
        msg = (
            f"escape of craft {pair[0]} and {pair[1]} at {when}: their distance "
            f"{distances_m[i]:.6g} m reached limits.max_length_m = "
            f"{float(limits.max_length_m):.6g} m"
        )
    elif kind == FaultKind.SINGULARITY:
        bound_deg = np.degrees(float(limits.max_abs_theta_rad))
        msg = (
            f"theta reached {np.degrees(theta_rad):.4g} deg at {when}: the reduced model is "
            "singular at |theta| = 90 deg (tan theta, paper Eq. 13-14) and is not integrated "
            f"through it (limits.max_abs_theta_deg = {bound_deg:g})"
        )
    elif kind == FaultKind.NONFINITE:
        msg = f"the state or its derivative became NaN or inf after {when}"
    elif kind == FaultKind.MAX_STEPS:
        msg = f"the integrator used all solver.max_steps = {max_steps} steps by {when}"
    elif kind == FaultKind.DT_MIN:
        msg = (
            f"the step size fell below solver.min_step_s = {min_step_s:g} s at {when} "
            "(the dynamics are too stiff or singular there for the chosen solver)"
        )
    elif kind == FaultKind.CONTROLLER_ERROR:
        msg = f"the controller failed after {when}: {detail}"
    else:
        msg = f"the integrator failed at {when}{': ' + detail if detail else ''}"
    return Fault(kind=kind.label, time_s=float(t_end), message=msg, craft=pair)


def _n_craft(n_pairs: int) -> int:
    n = 2
    while n * (n - 1) // 2 < n_pairs:
        n += 1
    return n


def _unrealizable_fault(t_end: float, u: np.ndarray, controller: str) -> Fault:
    from coulomb_formation.reporting import units

    shown = ", ".join(f"{v:.4g}" for v in units.to_display("product", u))
    p = float(np.prod(u))
    why = "Q12 Q13 Q23 < 0" if p < 0 else "exactly one is zero"
    law = f"controller {controller!r}" if controller else "the controller"
    msg = (
        f"{law} commanded charge products (Q12, Q13, Q23) = ({shown}) "
        f"{units.unit('product').symbol} at {_when(t_end)} that no real charges give ({why}, "
        "docs/physics.md#realizability), so the truth model's charges are NaN: "
        f"{REALIZABLE_LAWS}, which command realizable charges"
    )
    return Fault(
        kind=FaultKind.NONFINITE.label,
        time_s=float(t_end),
        message=msg,
        cause=UNREALIZABLE_PRODUCTS,
        remedy=REALIZABLE_LAWS,
        products_C2=(float(u[0]), float(u[1]), float(u[2])),
    )


@eqx.filter_jit
def _probe_points(loop, t_end, y_end, min_step_s):
    """The states of `vector_field_finite` (y_end, then y_end + h f(y_end) for `probe_steps`),
    their times, whether the vector field is finite at each, and the law's value there."""
    f0 = loop(t_end, y_end)
    hs = probe_steps(min_step_s)
    ts = jnp.concatenate([t_end[None], t_end + hs])
    ahead = y_end[None] + hs.reshape((-1,) + (1,) * y_end.ndim) * f0[None]
    ys = jnp.concatenate([y_end[None], ahead])  # not y_end + 0 f0: f0 may be NaN

    def at(point):
        t, y = point
        return jnp.all(jnp.isfinite(loop(t, y))), loop.law_value(t, y)

    finite, law = jax.lax.map(at, (ts, ys))
    return ts, ys, finite, law


def unrealizable_command(loop, t_end: float, y_end, min_step_s: float) -> np.ndarray | None:
    """The charge products (Q12, Q13, Q23) (C^2) that made the vector field NaN at a
    nonfinite fault, when no real charges give them; else None.

    Only a loop that turns a products law into charges (``loop.converts_products``: the truth
    model) can fail so: `charges_from_products` is NaN exactly where the products are not
    realizable (docs/physics.md#realizability). The diagnosis looks where `vector_field_finite`
    does (the end state, then the Euler points ahead of it): at the first point whose vector
    field is not finite, the law's products must be finite and not realizable (`is_realizable`)
    for this cause to be given; a NaN state, NaN products or realizable ones there give None.
    """
    from coulomb_formation.control.allocation import is_realizable

    y_end = jnp.asarray(y_end)
    if not getattr(loop, "converts_products", False) or not np.isfinite(np.asarray(y_end)).all():
        return None
    ts, ys, finite, law = (
        np.asarray(a) for a in _probe_points(loop, jnp.asarray(t_end), y_end, min_step_s)
    )
    for k in range(len(ts)):
        if finite[k]:
            continue
        u = law[k]
        if k > 0 and not np.isfinite(ys[k]).all():
            return None
        if np.isfinite(u).all() and not bool(is_realizable(u)):
            return u
        return None
    return None
