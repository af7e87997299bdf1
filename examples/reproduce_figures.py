"""Redraw figures 3-6 of Amestegui & Kelly (PI and adaptive force control) headless.

Fig. 3: PI control, applied vs desired force.   Fig. 4: PI control, angle q.
Fig. 5: adaptive control, applied vs desired force.   Fig. 6: adaptive control, angle q.

Usage: python examples/reproduce_figures.py [OUT_DIR] [DURATION_S]
"""

import sys
from pathlib import Path

from apfc import plot
from apfc.simulate import Simulator

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out")
duration = float(sys.argv[2]) if len(sys.argv) > 2 else 40.0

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
