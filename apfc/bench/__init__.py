"""The benchmarks of ``apfc bench``, one module each (``apfc.cli.tools.bench`` picks one by
its flags):

- ``work_precision``: apfc against the strongest peers (``apfc.peers``) at equal accuracy,
  with its reference, accuracy measures, report and figure (``apfc bench``; the ``bench``
  extra);
- ``sweep``: runs per minute of a paper study against a scipy loop (``--sweep``);
- ``gains``: a grid over the law's gains against one over the model's parameters
  (``--sweep --gains``);
- ``control_step``: nanoseconds per control step, C against CasADi (``--control-step``);
- ``sampled``: a sampled run against the continuous one (``--sampled``);
- ``diverging``: a failing run's time against its succeeding twin's (``--diverging``);
- ``reproduce``: ``apfc reproduce`` timed by part (``--reproduce``);
- ``robot``: a URDF robot's dynamics, apfc's compiled functions against Pinocchio's (``--robot``;
  the robots extra).

``apfc.bench_batches`` (``--batches``) and ``apfc.compliance`` (``--sensor``) hold the other two.
"""
