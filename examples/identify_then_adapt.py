"""Identify theta* from a log, then start the adaptive law from it.

1. A log: the paper's link under the non-adaptive law with a moving F_d (so that every
   group is excited), sampled at 1 kHz for 10 s, with sensor noise added to F and tau
   (0.01 N and 0.01 N m, seed 1) as a real arm's log would have.
2. ``apfc.identify`` on it: theta_hat per group with its standard error, beside the truth.
3. The same for the two-link arm (``planar_two_link``), a force per component.
4. The adaptive law from theta_hat = 0 and from the identification, from q0 = 1.1 near the
   contact: the force error of both, one figure (warm_start.png).

The command line does the same: ``apfc identify LOG.csv --json ident.json``, then
``apfc simulate --controller adaptive --theta0 @ident.json`` (docs/how-to.md).

Usage: python examples/identify_then_adapt.py [OUT_DIR]   (default: out/identify)
"""

import argparse
from pathlib import Path

import numpy as np

from apfc import Simulator, load
from apfc.canvas import figure, legend
from apfc.controllers import Adaptive
from apfc.identify import identify_result
from apfc.plot import save


def noisy(r, seed: int):
    """The run with noise on its logged F and tau (the estimator's view of a sensor)."""
    rng = np.random.default_rng(seed)
    r.F = r.F + 0.01 * rng.standard_normal(r.F.shape)
    r.tau = r.tau + 0.01 * rng.standard_normal(r.tau.shape)
    return r


def truth(model, name: str) -> float:
    """The true value of an identified entry (a switched group's in its switch combination)."""
    group, _, mode = name.partition(" [")
    s = [0.0 if f"{sw} = 0" in mode else 1.0 for sw in model.switches]
    return float(np.array(model.theta(model.params(), s)).ravel()[model.theta_names.index(group)])


def table(model, found) -> None:
    print(f"{model.name}: {found.rows} rows, rank {found.rank} of {len(found.names)}, "
          f"condition {found.condition:.3g}")
    print(f"  {'entry':<38}{'theta_hat':>14}{'std. error':>12}{'truth':>12}")
    for name, v, e in zip(found.names, found.theta, found.stderr, strict=True):
        print(f"  {name:<38}{v:>14.6g}{e:>12.2g}{truth(model, name):>12.6g}")
    for note in found.unexcited:
        print(f"  not identified: {note}")


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    link = load("single_link")
    log = noisy(Simulator(link, "nonadaptive", F_d="2 + 0.5*sin(2*t)", dt=0.001).run(10.0), seed=1)
    found = identify_result(log)
    table(link, found)

    arm = load("planar_two_link")
    log2 = noisy(Simulator(arm, "nonadaptive", F_d=["2 + 0.5*sin(2*t)", "1 + 0.3*sin(3*t)"], dt=0.001).run(10.0),
                 seed=2)
    table(arm, identify_result(log2))

    cold = Simulator(link, Adaptive()).run(10.0, q0=1.1)
    warm = Simulator(link, Adaptive(theta0=found.theta0())).run(10.0, q0=1.1)
    fig, (ax,) = figure(1, 3.6)
    for r, label in ((cold, "theta_hat(0) = 0"), (warm, "theta_hat(0) from the identification")):
        s = r.summary()["settling_time"]
        ax.semilogy(r.t, np.abs(r.F - r.F_d) + 1e-16, label=f"{label} (within 2 % from {s:.2f} s)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|F - F_d| (N)")
    ax.set_title("the adaptive law from zero and from an identification (single_link, q0 = 1.1)")
    legend(ax)
    print(f"wrote {save(fig, out / 'warm_start.png')}")


if __name__ == "__main__":
    cli = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    cli.add_argument("out", nargs="?", type=Path, default=Path("out/identify"),
                     help="the folder of its figure (default: out/identify; out/ is git-ignored)")
    main(cli.parse_args().out)
