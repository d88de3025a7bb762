"""The JAAD crossing benchmark of Kotseruba, Rasouli & Tsotsos (WACV 2021) for this
project's models: :mod:`.samples` (the benchmark's sample generation), :mod:`.inputs`
(its box + speed inputs and our feature sets on the same samples), :mod:`.metrics`,
:mod:`.models` (FLDCRF with class weights, logistic regression), :mod:`.run` (fits,
selection on val, test metrics) and :mod:`.report` (published rows beside ours).
``pystanfldcrf benchmark jaad-crossing`` runs it."""
