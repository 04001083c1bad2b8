"""Units at the edges (scenario files, MAVLink, reports), each conversion defined once.

Every name reads as "SI per unit": multiply a value in the unit by it to get SI, divide an SI
value by it to get the unit (speed_ms = speed_kmh * MS_PER_KMH; speed_kmh = speed_ms /
MS_PER_KMH). Inside the code everything is SI (m, s, m/s, rad, kg, N).
"""

from __future__ import annotations

M_PER_KM = 1000.0
MS_PER_KMH = 1000.0 / 3600.0  # km/h -> m/s
M_PER_FT = 0.3048  # international foot
M_PER_NM = 1852.0  # international nautical mile
MS_PER_KT = M_PER_NM / 3600.0  # knot -> m/s
MS_PER_FTMIN = M_PER_FT / 60.0  # ft/min (vertical rate) -> m/s
N_PER_KN = 1000.0  # kilonewton -> N

__all__ = [
    "MS_PER_FTMIN",
    "MS_PER_KMH",
    "MS_PER_KT",
    "M_PER_FT",
    "M_PER_KM",
    "M_PER_NM",
    "N_PER_KN",
]
