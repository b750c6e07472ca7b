"""Physical constants (SI)."""

import math

#: Vacuum permeability [T m / A]: the value 4 pi 1e-7 of the reference study (the 2019 SI
#: value differs from it by 1e-10 relative).
MU0 = 4e-7 * math.pi
