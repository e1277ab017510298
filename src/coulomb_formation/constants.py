"""Physical constants (SI), each with its source."""

import math

#: Earth's gravitational parameter, m^3/s^2 (IERS Conventions 2010, Table 1.1; EGM2008/WGS 84).
MU_EARTH = 3.986004418e14

#: Coulomb constant 1/(4 pi eps0), N m^2/C^2 (CODATA 2018).
COULOMB_CONSTANT_CODATA = 8.9875517923e9

#: Coulomb constant as used by the seed paper (Shi et al. 2017, below Eq. 10), N m^2/C^2.
COULOMB_CONSTANT_PAPER = 8.99e9

#: Vacuum permittivity, F/m (CODATA 2018). The library computes sphere charges and potentials
#: from the scenario's Coulomb constant instead, eps0 = 1/(4 pi k_c) (physics/coulomb.py), so that
#: a scenario's forces and potentials agree; 1/(4 pi EPSILON_0) = COULOMB_CONSTANT_CODATA to 4e-12.
EPSILON_0 = 8.8541878128e-12

#: GEO mean motion = the Earth's sidereal rotation rate, rad/s: 2 pi 1.002737909350795 / 86 400 s
#: = 7.2921158553e-5 rad/s (the ratio of the sidereal to the UT1 day, Aoki et al. 1982) rounded
#: to 8 significant digits. It is not the IERS Conventions 2010 nominal value 7.292115e-5 rad/s,
#: which is 1.2e-7 (relative) lower (docs/physics.md#constants).
GEO_MEAN_MOTION = 7.2921159e-5

#: GEO radius, m, from MU_EARTH and GEO_MEAN_MOTION (r = (mu / n^2)^(1/3) ~ 42 164 km).
GEO_RADIUS_M = (MU_EARTH / GEO_MEAN_MOTION**2) ** (1.0 / 3.0)

#: The mean motion printed in the seed paper's Section 3, rad/s (the Moon's, docs/physics.md#e9).
PAPER_PRINTED_MEAN_MOTION = 2.661699e-6

#: Elementary charge, C (exact in the SI since 2019; CODATA 2018).
ELEMENTARY_CHARGE_C = 1.602176634e-19

#: Electron mass, kg (CODATA 2018).
ELECTRON_MASS_KG = 9.1093837015e-31

#: Atomic mass constant (1 u = 1 Da), kg (CODATA 2018). A proton is 1.007276467 u.
ATOMIC_MASS_UNIT_KG = 1.66053906660e-27

#: Earth's equatorial radius, m (IERS Conventions 2010, Table 1.1: 6378136.6 m), the radius of
#: the cylindrical shadow of physics/plasma.py (docs/physics.md#plasma).
EARTH_RADIUS_M = 6378136.6

PI = math.pi
