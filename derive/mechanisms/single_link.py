"""The paper's example (section 4): one revolute link pushing a mass onto a spring-damper.

Robot: ``d q'' - (1/2) m_r g r sin(q) + r cos(q) F = tau``.
Passive mechanism: ``m x'' + b delta x' + k delta (x + L_m - L_r) = F`` with
``x = r sin(q)`` and ``delta = 1`` when ``x > L_r - L_m`` (the mass touches the spring).
Only the link length ``r`` and gravity ``g`` are known to the controller.
"""

import sympy as sp

from derive.mechanism import Mechanism, Switch, q, x, xdot

r, g = sp.symbols("r g", positive=True)
d, m_r, m, b, k = sp.symbols("d m_r m b k", positive=True)
L_m, L_r = sp.symbols("L_m L_r", positive=True)
delta = sp.Symbol("delta", nonnegative=True)

MECHANISM = Mechanism(
    name="single_link",
    description="Single revolute link rigidly attached to a mass that meets a spring-damper "
    "(Amestegui & Kelly, section 4).",
    known=(r, g),
    unknown=(d, m_r, m, b, k, L_m, L_r),
    H=d,
    C=sp.Integer(0),
    G=-sp.Rational(1, 2) * m_r * g * r * sp.sin(q),
    x_of_q=r * sp.sin(q),
    Hp_star=m,
    Cp_star=b * delta * xdot,
    Gp_star=k * delta * (x + L_m - L_r),
    switches=(Switch(delta, x - (L_r - L_m), "the mass touches the spring"),),
    defaults={"r": 1.0, "g": 9.81, "d": 20.0, "m_r": 20.0, "m": 5.0, "b": 10.0,
              "k": 1000.0, "L_m": 0.2, "L_r": 1.1},
    source="derive/mechanisms/single_link.py",
)
