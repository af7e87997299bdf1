"""Redraw figures 3-6 of Amestegui & Kelly (PI and adaptive force control) headless.

Fig. 3: PI control, applied vs desired force.   Fig. 4: PI control, angle q.
Fig. 5: adaptive control, applied vs desired force.   Fig. 6: adaptive control, angle q.

Usage: python examples/reproduce_figures.py [OUT_DIR] [DURATION_S]   (default: out/figures, 40 s)
"""

import argparse
from pathlib import Path

from apfc import plot
from apfc.simulate import Simulator

cli = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
cli.add_argument("out", nargs="?", type=Path, default=Path("out/figures"),
                 help="the folder of fig3.png ... fig6.png (default: out/figures; out/ is git-ignored)")
cli.add_argument("duration", nargs="?", type=float, default=40.0, help="seconds of each run (default 40)")
args = cli.parse_args()
out, duration = args.out, args.duration

pi = Simulator("single_link", "pi").run(duration)
adaptive = Simulator("single_link", "adaptive").run(duration)

plot.save(plot.force_figure(pi, "Fig. 3 - PI control: applied and desired force", zoom=3.5), out / "fig3.png")
plot.save(plot.angle_figure(pi, "Fig. 4 - PI control: angular position q", zoom=3.5), out / "fig4.png")
plot.save(plot.force_figure(adaptive, "Fig. 5 - adaptive control: applied and desired force"), out / "fig5.png")
plot.save(plot.angle_figure(adaptive, "Fig. 6 - adaptive control: angular position q"), out / "fig6.png")
for name, r in (("PI", pi), ("adaptive", adaptive)):
    s = r.summary()
    print(f"{name}: final F - F_d = {s['final_F_minus_F_d']:.3g} N, {s['contacts']} contacts")
print(f"figures in {out}/")
