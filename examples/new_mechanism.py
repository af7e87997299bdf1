"""A new mechanism, end to end: write its file, derive it, simulate it, plot it.

A revolute link (inertia d, viscous friction b_r) presses a mass m onto a soft wall
through x = r sin(q); the wall is a spring k with damper b, reached at x > L. The
controller knows r and L; everything else is unknown to it.

Usage: python examples/new_mechanism.py [OUT_DIR]   (default: out/new_mechanism)
"""

import argparse
import subprocess
import sys
from pathlib import Path

from apfc import Adaptive, Simulator, load, plot

cli = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
cli.add_argument("out", nargs="?", type=Path, default=Path("out/new_mechanism"),
                 help="the folder of the mechanism file, its module and figures "
                      "(default: out/new_mechanism; out/ is git-ignored)")
out = cli.parse_args().out
out.mkdir(parents=True, exist_ok=True)

# 1. Describe the mechanism. Expressions are data: they are parsed, never executed.
(out / "pressing_link.toml").write_text('''
[mechanism]
name = "pressing_link"
description = "A link pressing a mass onto a soft wall."

[parameters]
known = ["r", "L"]
unknown = ["d", "b_r", "m", "k", "b"]

[robot]                       # or: kinetic = "d*qdot**2/2", dissipation = "b_r*qdot**2/2"
H = "d"
C = "b_r*qdot"
G = "0"

[kinematics]
x = "r*sin(q)"
q_range = [-1.2, 1.2]

[passive]
H = "m"
C = "delta*b*xdot"
G = "delta*k*(x - L)"

[[switch]]
name = "delta"
guard = "x > L"

[defaults]
r = 1.0
L = 0.5
d = 2.0
b_r = 0.5
m = 1.0
k = 500.0
b = 20.0
''')

# 2. Derive it: the regressor, theta* and the CasADi builders, into out/pressing_link.py.
subprocess.run([sys.executable, "-m", "apfc.cli", "derive", str(out / "pressing_link.toml"),
                "--out", str(out)], check=True)
model = load(out / "pressing_link.py")
print("parameter groups:", ", ".join(model.theta_names))

# 3. Simulate the adaptive law (Gamma given by group name) and plot.
gamma = {name: (1000.0 if "k" in name else 10.0) for name in model.theta_names}
result = Simulator(model, Adaptive(K_i=800.0, gamma=gamma)).run(20.0)
plot.save(plot.force_figure(result, "pressing_link: adaptive force control"), out / "force.png")
plot.save(plot.parameters_figure(result, "pressing_link: estimates"), out / "parameters.png")
s = result.summary()
print(f"final F - F_d = {s['final_F_minus_F_d']:.2e} N after {s['contacts']} contact(s); figures in {out}/")
