"""The experiments built on the library: each reproduces or extends a result of the paper
and writes a report under ``reports/``.

- :mod:`.jaad`: the JAAD reproduction (``pystanfldcrf reproduce jaad``), its studies in
  :mod:`.jaad.studies`;
- :mod:`.ntu_sim`: the NTU experiment on scenes of :mod:`pystanfldcrf.simulator`
  (``pystanfldcrf demo``), its studies in :mod:`.ntu_sim.studies`;
- :mod:`.crossing_benchmark`: the JAAD crossing benchmark of Kotseruba et al. (WACV 2021,
  ``pystanfldcrf benchmark jaad-crossing``);
- :mod:`.multilabel_example`: the worked two-label example of reports/multilabel.md.

:mod:`.reporting` holds what their report writers share (number formats, markdown tables,
atomic publishing).

The library core (estimators, inference, structure, sequences, toolchain, Stan I/O,
features, evaluation) imports nothing from here (tests/test_imports.py holds it).
"""
