"""Studies of the simulated NTU experiment. Each module is one bounded study whose
docstring states its variants and selection rule; run one as
``python -m pystanfldcrf.experiments.ntu_sim.studies.<name> --help``."""
