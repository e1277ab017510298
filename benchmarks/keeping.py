"""The keeping scenarios against their targets, on the chosen model variants.

    python benchmarks/keeping.py [--set KEY=VALUE ...] [--only SUBSTRING]

Prints, for each variant, the last-6-h maxima of |theta|, |psi|, |l12 - 40|, |l23 - 30|, the peak
craft potential (the run's own ``potential`` with realistic actuation, else that of isolated 2 m
spheres carrying the charges), whether every sample is realizable and within the 40 kV limit, the
time after which |theta| < 0.02, |psi| < 0.01 and both length errors < 0.5 m hold to the end, and
the wall time (compilation included); for the runs with emitters (`keeping-storm`,
`keeping-storm-booms`, docs/actuation.md) also the peak emitter current against its limit and
each craft's mean power. ``--only`` runs the variants whose name contains the text.
"""

import sys
import time

import numpy as np

from coulomb_formation.physics.coulomb import sphere_potential
from coulomb_formation.reporting.metrics import settling_time_s
from coulomb_formation.results import actuation_summary
from coulomb_formation.scenario import load_scenario
from coulomb_formation.simulation import simulate

#: variant -> (scenario, overrides)
VARIANTS = {
    "reduced": ("keeping", []),
    "reduced, lambda = 200 m": ("keeping", ["physics.debye_length_m=200"]),
    "truth (cartesian)": ("keeping", ["formation.model=cartesian"]),
    "truth, storm, potential actuation": ("keeping-storm", []),
    "truth, storm, body + 2 booms": ("keeping-storm-booms", []),
}


def settle_time_h(ds):
    """The time (h) from which all four keeping targets hold to the end (NaN: not at the end)."""
    ok = (
        (np.abs(ds.theta) <= 0.02)
        & (np.abs(ds.psi) <= 0.01)
        & (np.abs(ds.l12 - 40) <= 0.5)
        & (np.abs(ds.l23 - 30) <= 0.5)
    ).values
    return float(settling_time_s(ds.time.values, ok)) / 3600


def peak_potential_V(sc, ds) -> float:
    """The run's own peak ``potential`` with realistic actuation, else that of isolated spheres of
    the formation's radius carrying the peak charge."""
    if "potential" in ds:
        return float(np.abs(ds.potential).max())
    q = np.stack([ds.q1, ds.q2, ds.q3])
    ph = sc.physics
    peak_q = np.nanmax(np.abs(q))
    return float(
        sphere_potential(peak_q, sc.formation.radius_m, ph.debye_length_m, ph.coulomb_constant)
    )


def metrics(sc, ds) -> dict:
    """The keeping metrics of one run: last-6-h maxima, peak potential (kV), whether every
    sample is realizable and within the potential limit (and the emitter current within its
    limit), the settle time (h); with emitters the peak current (mA), its limit and the mean
    power per craft (W)."""
    last = ds.where(ds.time >= float(ds.time[-1]) - 6 * 3600, drop=True)
    peak_v = peak_potential_V(sc, ds)
    ok = bool(ds.realizable.all()) and peak_v <= sc.formation.max_potential_V * (1 + 1e-9)
    out = {
        "theta": float(abs(last.theta).max()),
        "psi": float(abs(last.psi).max()),
        "dl12": float(abs(last.l12 - 40).max()),
        "dl23": float(abs(last.l23 - 30).max()),
        "peak_kV": peak_v / 1e3,
        "ok": ok,
        "settled_h": settle_time_h(ds),
    }
    if "power" in ds:
        act = actuation_summary(ds)
        limit = min(act["max_current_A"])
        out["peak_mA"] = max(act["peak_abs_emitter_current_A"]) * 1e3
        out["limit_mA"] = limit * 1e3
        out["mean_power_W"] = list(act["mean_power_W"])
        out["ok"] = ok and out["peak_mA"] <= out["limit_mA"]
    return out


HEADER = (
    f"{'variant':34s} {'|th|':>8s} {'|psi|':>8s} {'|dl12|':>8s} {'|dl23|':>8s} "
    f"{'peak kV':>8s} {'ok':>4s} {'settled h':>9s} {'wall s':>7s} "
    f"{'peak mA / limit':>15s}  mean W per craft"
)


def row(name, m, wall) -> str:
    power = ""
    if "peak_mA" in m:
        current = f"{m['peak_mA']:.3f} / {m['limit_mA']:g}"
        power = f"{current:>15s}  " + ", ".join(f"{p:.1f}" for p in m["mean_power_W"])
    return (
        f"{name:34s} {m['theta']:8.1e} {m['psi']:8.1e} {m['dl12']:8.2f} {m['dl23']:8.2f} "
        f"{m['peak_kV']:8.2f} {'yes' if m['ok'] else 'NO':>4s} {m['settled_h']:9.1f} "
        f"{wall:7.1f} {power}"
    )


def main(extra, only=""):
    print(HEADER)
    for name, (scenario, overrides) in VARIANTS.items():
        if only not in name:
            continue
        t0 = time.perf_counter()
        try:
            sc = load_scenario(scenario, overrides + extra)
            ds = simulate(sc)
        except Exception as exc:  # report and go on: a variant may not be available
            print(f"{name:34s} failed: {exc}")
            continue
        print(row(name, metrics(sc, ds), time.perf_counter() - t0), flush=True)


if __name__ == "__main__":
    args = sys.argv[1:]
    extra = [args[i + 1] for i, a in enumerate(args) if a == "--set"]
    only = next((args[i + 1] for i, a in enumerate(args) if a == "--only"), "")
    main(extra, only)
