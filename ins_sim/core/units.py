"""Engineering units of the configuration files, as factors to SI (multiply to convert).

A key such as ``bias_deg_per_h`` holds a value in deg/h; ``value * DEG_PER_H`` is rad/s.
"""

from __future__ import annotations

import math

#: arcsecond -> rad
ARCSEC = math.pi / (180.0 * 3600.0)
#: deg/h -> rad/s
DEG_PER_H = math.pi / 180.0 / 3600.0
#: deg/sqrt(h) -> rad/sqrt(s) (angle random walk)
DEG_PER_SQRT_H = math.pi / 180.0 / 60.0
#: standard gravity g, m/s^2 (BIPM; the g of ``g^2/Hz`` and of the micro-g below)
STANDARD_GRAVITY = 9.80665
#: micro-g -> m/s^2 (written out: ``STANDARD_GRAVITY * 1e-6`` rounds differently in the last bit)
UG = 9.80665e-6
#: m/s/sqrt(h) -> m/s/sqrt(s) (velocity random walk)
M_PER_S_PER_SQRT_H = 1.0 / 60.0
