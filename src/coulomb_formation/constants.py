"""Physical constants (SI), each with its source."""

import math

#: Earth's gravitational parameter, m^3/s^2 (IERS Conventions 2010, Table 1.1; EGM2008/WGS 84).
MU_EARTH = 3.986004418e14

#: Coulomb constant 1/(4 pi eps0), N m^2/C^2 (CODATA 2018).
COULOMB_CONSTANT_CODATA = 8.9875517923e9

#: Coulomb constant as used by the seed paper (Shi et al. 2017, below Eq. 10), N m^2/C^2.
COULOMB_CONSTANT_PAPER = 8.99e9

#: Vacuum permittivity, F/m (CODATA 2018).
EPSILON_0 = 8.8541878128e-12

#: Sidereal rotation rate of the Earth = GEO mean motion, rad/s (IERS Conventions 2010).
GEO_MEAN_MOTION = 7.2921159e-5

#: GEO radius, m, from MU_EARTH and GEO_MEAN_MOTION (r = (mu / n^2)^(1/3) ~ 42 164 km).
GEO_RADIUS_M = (MU_EARTH / GEO_MEAN_MOTION**2) ** (1.0 / 3.0)

#: The mean motion printed in the seed paper's Section 3, rad/s (the Moon's, see physics.md #9).
PAPER_PRINTED_MEAN_MOTION = 2.661699e-6

PI = math.pi
