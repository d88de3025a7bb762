"""Studies of the JAAD experiment. Each module is one bounded study whose docstring states
its variants and selection rule; run one as
``python -m pystanfldcrf.experiments.jaad.studies.<name> --help``."""
