"""The campaign of the tests (tests/test_campaign.py, the session's `campaign_store` in
conftest.py): short runs (0.5 h, 5 min outputs) of the paper scenario with two dispersions, a few
runs in batches of 4, sharing one compiled batch function through campaign.plan_for's cache."""

DISPERSIONS = [
    'dispersions."initial.l12"={dist="uniform",low=40.5,high=41.5}',
    'dispersions."initial.theta"={dist="normal",mean=0.1,std=0.01}',
]
SHORT = ["duration_h=0.5", "output_dt_s=300"]
RUNS, BATCH, SEED = 10, 4, 7


def assert_same_store(a, b):
    """Two campaign stores hold the same campaign: identical but for the time they were made
    (``created_utc``, provenance.attributes)."""
    import xarray as xr

    strip = {"created_utc": None}
    xr.testing.assert_identical(a.assign_attrs(strip), b.assign_attrs(strip))
