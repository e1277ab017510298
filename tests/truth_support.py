"""Test helpers for the truth-model tests: a tight diffrax integrator and closed forms.

Kept separate from the library so the tests do not depend on the simulation front end.
"""

import diffrax as dfx
import equinox as eqx
import numpy as np


@eqx.filter_jit
def integrate(field, y0, args, ts, rtol=1e-12, atol=1e-15):
    """Dopri8 with a PID controller, stepping exactly onto ts; returns the states at ts.

    Stepping onto the output times avoids Dopri8's lower-order dense interpolant (which alone
    costs ~1e-9 relative at rtol 1e-12).
    """
    sol = dfx.diffeqsolve(
        dfx.ODETerm(field),
        dfx.Dopri8(),
        t0=ts[0],
        t1=ts[-1],
        dt0=1.0,
        y0=y0,
        args=args,
        saveat=dfx.SaveAt(ts=ts),
        stepsize_controller=dfx.ClipStepSizeController(
            dfx.PIDController(rtol=rtol, atol=atol), step_ts=ts
        ),
        max_steps=100_000,
    )
    return sol.ys


def clohessy_wiltshire(state0, mean_motion, t):
    """Closed-form CW solution (Vallado, Fundamentals of Astrodynamics, 4th ed., Eq. 6-66).

    state0 = (x, y, z, vx, vy, vz), x radial, y along-track; returns positions (len(t), 3).
    """
    x0, y0, z0, vx, vy, vz = (float(v) for v in state0)
    n = float(mean_motion)
    t = np.asarray(t, dtype=float)
    c, s = np.cos(n * t), np.sin(n * t)
    x = (4 - 3 * c) * x0 + s / n * vx + 2 / n * (1 - c) * vy
    y = 6 * (s - n * t) * x0 + y0 - 2 / n * (1 - c) * vx + (4 * s - 3 * n * t) / n * vy
    z = c * z0 + s / n * vz
    return np.stack([x, y, z], axis=-1)
