"""coulomb-formation: modelling, control and simulation of Coulomb spacecraft formations.

JAX is switched to float64 on import: every array in the package is double precision.
"""

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
