"""Named conversion factors. Everything inside the workbench is SI; these are used at the edges."""

import math

MPS_PER_KMH = 1.0 / 3.6
KMH_PER_MPS = 3.6
MPS_PER_MPH = 0.44704
M_PER_MILE = 1609.344
M_PER_FOOT = 0.3048
RAD_PER_S_PER_RPM = 2.0 * math.pi / 60.0
RPM_PER_RAD_PER_S = 60.0 / (2.0 * math.pi)
S_PER_H = 3600.0
AS_PER_AH = 3600.0
G_PER_KG = 1000.0
W_PER_KW = 1000.0
J_PER_MJ = 1.0e6
J_PER_KWH = 3.6e6
KM_PER_M = 1.0e-3
GRAVITY_MPS2 = 9.81
AIR_DENSITY_KG_PER_M3 = 1.2
