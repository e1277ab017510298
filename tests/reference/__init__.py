"""Independent reference implementations used by the tests (NumPy/SciPy only, no JAX).

Nothing here imports `coulomb_formation`: these modules are the other side of a comparison.
"""
