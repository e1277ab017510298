"""The `keeping` scenario against its targets, on the chosen model variants.

    python benchmarks/keeping.py [--set KEY=VALUE ...]

Prints, for each variant, the last-6-h maxima of |theta|, |psi|, |l12 - 40|, |l23 - 30|, the peak
sphere potential (2 m spheres), whether every sample is realizable and within the 40 kV limit,
the time after which |theta| < 0.02, |psi| < 0.01 and both length errors < 0.5 m hold to the end,
and the wall time (compilation included).
"""

import sys
import time

import numpy as np

from coulomb_formation.physics.coulomb import sphere_potential
from coulomb_formation.scenario import load_scenario
from coulomb_formation.simulation import simulate

VARIANTS = {
    "reduced": [],
    "reduced, lambda = 200 m": ["physics.debye_length_m=200"],
    "truth (cartesian)": ["formation.model=cartesian"],
}


def settle_time_h(ds):
    ok = (
        (np.abs(ds.theta) <= 0.02)
        & (np.abs(ds.psi) <= 0.01)
        & (np.abs(ds.l12 - 40) <= 0.5)
        & (np.abs(ds.l23 - 30) <= 0.5)
    ).values
    bad = np.nonzero(~ok)[0]
    return (
        float(ds.time[bad[-1] + 1]) / 3600
        if len(bad) and bad[-1] + 1 < len(ok)
        else (0.0 if not len(bad) else float("nan"))
    )


def metrics(sc, ds) -> dict:
    """The keeping metrics of one run: last-6-h maxima, peak potential (kV), whether every
    sample is realizable and within the potential limit, and the settle time (h)."""
    last = ds.where(ds.time >= float(ds.time[-1]) - 6 * 3600, drop=True)
    q = np.stack([ds.q1, ds.q2, ds.q3])
    ph = sc.physics
    peak_q = np.nanmax(np.abs(q))
    peak_v = float(
        sphere_potential(peak_q, sc.formation.radius_m, ph.debye_length_m, ph.coulomb_constant)
    )
    ok = bool(ds.realizable.all()) and peak_v <= sc.formation.max_potential_V * (1 + 1e-9)
    return {
        "theta": float(abs(last.theta).max()),
        "psi": float(abs(last.psi).max()),
        "dl12": float(abs(last.l12 - 40).max()),
        "dl23": float(abs(last.l23 - 30).max()),
        "peak_kV": peak_v / 1e3,
        "ok": ok,
        "settled_h": settle_time_h(ds),
    }


HEADER = (
    f"{'variant':26s} {'|th|':>8s} {'|psi|':>8s} {'|dl12|':>8s} {'|dl23|':>8s} "
    f"{'peak kV':>8s} {'ok':>4s} {'settled h':>9s} {'wall s':>7s}"
)


def row(name, m, wall) -> str:
    return (
        f"{name:26s} {m['theta']:8.1e} {m['psi']:8.1e} {m['dl12']:8.2f} {m['dl23']:8.2f} "
        f"{m['peak_kV']:8.2f} {'yes' if m['ok'] else 'NO':>4s} {m['settled_h']:9.1f} {wall:7.1f}"
    )


def main(extra):
    print(HEADER)
    for name, overrides in VARIANTS.items():
        t0 = time.perf_counter()
        try:
            sc = load_scenario("keeping", overrides + extra)
            ds = simulate(sc)
        except Exception as exc:  # report and go on: a variant may not be available
            print(f"{name:26s} failed: {exc}")
            continue
        print(row(name, metrics(sc, ds), time.perf_counter() - t0))


if __name__ == "__main__":
    args = sys.argv[1:]
    extra = [args[i + 1] for i, a in enumerate(args) if a == "--set"]
    main(extra)
