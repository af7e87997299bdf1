"""Your own control law: write it, run it, compare it, draw it, sample it, make it C.

The law here is one the project does not ship: explicit force control with a
feed-forward of the measured force, gravity compensation and joint damping,

    tau = G(q) + J^T [F + K_p F~ + K_i int F~] - K_v q',    F~ = F_d - F.

The feed-forward J^T F cancels the mass's reaction on the robot, so in contact the link
is an admittance driven by the force error. With the mass, the robot's inertia seen at
the contact M = d/J^2 and the wall (k, b), the loop's characteristic polynomial is
(M + K_p m) s^3 + (K_v/J^2 + K_p b + K_i m) s^2 + (K_p k + K_i b) s + K_i k, and the
gains below satisfy its Routh condition at the contact angle (K_p = 0.5, K_i = 20,
K_v = 5, say, do not: that run bounces off the wall and never settles).

A law is a ``Controller``: ``law(model, sig)`` returns (tau, the rates of the law's own
states) as CasADi expressions of the signals ``sig`` (q, qdot, F, F_d, the states xc,
whose first n entries are int F~, the model parameters p, the switches s). The torque
must be affine in the measured F: the closed loop solves the force/torque loop exactly,
and a law that is not is refused in one line.

Usage: python examples/own_law.py [OUT_DIR]   (default: out/own_law)
"""

import argparse
from pathlib import Path

import casadi as ca

from apfc import Controller, Signals, Simulator, plot
from apfc.controllers import Sampled
from apfc.controllers.base import integral, jacobian_transpose
from apfc.step import generate


class ExplicitForce(Controller):
    """Explicit force control with force feed-forward, gravity compensation and damping."""

    name = "explicit"

    def __init__(self, K_p: float = 3.0, K_i: float = 2.0, K_v: float = 150.0):
        self.K_p, self.K_i, self.K_v = float(K_p), float(K_i), float(K_v)

    def law(self, model, sig: Signals):
        G = model.joint_space(sig).G  # the robot's gravity, its own model
        F_err = sig.F_d - sig.F
        push = sig.F + self.K_p * F_err + self.K_i * integral(model, sig)
        tau = G + ca.mtimes(jacobian_transpose(model, sig), push) - self.K_v * sig.qdot
        return tau, F_err  # the only state is int F~: its rate is F~

    def describe(self) -> str:
        return f"explicit force control, K_p = {self.K_p:g}, K_i = {self.K_i:g}, K_v = {self.K_v:g}"


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    law = ExplicitForce()

    # 1. Run it on the paper's mechanism and compare it with the paper's laws.
    print(f"{'law':<12} {'final F - F_d':>14} {'settles':>9} {'contacts':>9}")
    runs = {}
    for name, ctrl in (("explicit", law), ("adaptive", "adaptive"), ("nonadaptive", "nonadaptive")):
        r = runs[name] = Simulator("single_link", ctrl).run(40.0)
        s = r.summary()
        settles = "never" if s["settling_time"] is None else f"{s['settling_time']:.2f} s"
        print(f"{name:<12} {s['final_F_minus_F_d']:>14.3g} {settles:>9} {s['contacts']:>9}")

    # 2. Its figures, as for any run.
    r = runs["explicit"]
    print(f"wrote {plot.save(plot.force_figure(r, law.describe(), zoom=5.0), out / 'explicit.force.png')}")
    print(f"wrote {plot.save(plot.motion_figure(r, law.describe()), out / 'explicit.motion.png')}")
    r.to_csv(out / "explicit.csv")

    # 3. Sampled at 1 kHz (zero-order hold, forward Euler on int F~), with noise on F.
    sampled = Simulator("single_link", Sampled(law, 1000.0, noise_F=0.01, seed=1)).run(20.0)
    print(f"sampled at 1 kHz, 0.01 N noise: final F - F_d = {sampled.summary()['final_F_minus_F_d']:.3g} N")

    # 4. Its control step as C, for a fixed-rate loop on hardware.
    paths = generate("single_link", law, out / "c")
    print("wrote " + ", ".join(str(p) for p in paths))


if __name__ == "__main__":
    cli = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    cli.add_argument("out", nargs="?", type=Path, default=Path("out/own_law"),
                     help="the folder of its figures, CSV and C code (default: out/own_law; out/ is git-ignored)")
    main(cli.parse_args().out)
