"""The JAAD experiment: annotations -> sequence rules -> features -> protocol -> report.

Imports run one way, each module using only those above it:

- :mod:`.loader`: the cached XML loader (``load_jaad(root=None)`` -> tables of boxes,
  behaviour tags, attributes, ego-vehicle actions, traffic);
- :mod:`.camera`: the documented approximate pinhole camera (JAAD has no calibration),
  used by the rules (depth of the standing critical point) and by the features;
- :mod:`.rules`: the paper's four sequence types at 15 fps with event instants, the
  selection rules and ``select_sequences(mode="paper"|"all")``;
- :mod:`.features`: the systems (mtn, mtn+veh, mtn+veh+sta) via pystanfldcrf.features;
- :mod:`.protocol`: the stages of one run (prepare the sequences, run one system's nested
  CV, its fingerprint, the protocol as results.json states it) and the systems' settings
  on JAAD;
- :mod:`.report`: results.json, figures and README.md (a package: the paper's figures,
  analysis, table rows, one function per README section);
- :mod:`.runs`: ``reproduce jaad`` as a library call (every system run or reused from its
  record, the report rewritten after each); the CLI only parses options and prints.

Pieces the simulated experiment shares live in :mod:`pystanfldcrf.evaluation`
(``training_labels`` in :mod:`..evaluation.labels`, the per-system run records in
:mod:`..evaluation.records`), so neither experiment imports the other.
"""
