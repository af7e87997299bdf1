"""Call the generated CasADi functions of the paper's mechanism directly.

The generated module (generated/single_link.py) builds plain CasADi Functions; a script
can evaluate them numerically, differentiate them, or compose them into its own
expressions. No SymPy is needed at run time. It prints what it finds and writes nothing.

Usage: python examples/call_generated_functions.py
"""

import argparse

import casadi as ca
import numpy as np

from apfc import load

argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()

model = load("single_link")
p = model.params()                        # defaults, in model.parameters order
known = model.known_values(p)             # [r, g]: all the adaptive law may use

# The regressor Phi(q, qdot, F) of (3.7) and theta*(p, delta) at a point in contact.
q, qdot, F, delta = 1.0, 0.3, 2.0, 1.0
Phi = np.array(model.regressor(q, qdot, F, known, [delta])).ravel()
theta = np.array(model.theta(p, [delta])).ravel()
for name, phi_i, theta_i in zip(model.theta_names, Phi, theta, strict=True):
    print(f"{name:>26}:  Phi = {phi_i:+.6f}   theta* = {theta_i:+.3f}")
print(f"Phi . theta* = {Phi @ theta:.6f}  (the right-hand side of (3.7))")

# A Jacobian by CasADi's AD: d Phi / d(q, qdot, F), built symbolically and evaluated.
qs, qds, Fs = ca.SX.sym("q"), ca.SX.sym("qdot"), ca.SX.sym("F")
phi_sym = model.regressor(qs, qds, Fs, ca.DM(known), [delta])
dPhi = ca.Function("dPhi", [qs, qds, Fs], [ca.jacobian(phi_sym, ca.vertcat(qs, qds, Fs))])
print("dPhi/d(q, qdot, F) =\n", np.array(dPhi(q, qdot, F)))

# The plant's acceleration and force for a torque law tau = tau0 + tau_F * F.
qdd, force, den, _ = model.plant(q, qdot, p, [delta], 5.0, 0.0)
print(f"with tau = 5 N m: q'' = {float(qdd):.4f} rad/s^2, F = {float(force):.4f} N")
