"""The estimator's evaluation on a held-out split, in the layout of the paper's Table I (``goatd eval``).

Each module does one job, and each imports only those above it in this list:

* :mod:`policy.evaluation.metrics`: the errors of Table I on arrays of estimates and targets, and their pooling;
* :mod:`policy.evaluation.scoring`: stepping any estimator through a split's runs, grouping them into scenario
  rows, the summary and the headline figures;
* :mod:`policy.evaluation.unforeseen`: the held-out faults no training run shows (``u_*`` scenarios), the belief
  encoder against the ungated ablation;
* :mod:`policy.evaluation.targets`: the limits the figures must reach, checked with their margins;
* :mod:`policy.evaluation.report`: ``eval.md`` and ``eval.json``.

The figures are :mod:`policy.plots`.
"""
