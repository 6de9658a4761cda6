"""Analysis of a symreward store: it reads the SQLite store only (never the training code).

Modules, one job each:

- :mod:`analysis.load`: open a store read-only and take one consistent snapshot;
- :mod:`analysis.expressions`: parsed/simplified forms, the best distinct expressions;
- :mod:`analysis.semantics`: outputs on fixed probe states, behavioural distances;
- :mod:`analysis.clustering`: clusters by behaviour and by tree edit distance;
- :mod:`analysis.diversity`: per-generation diversity and bloat;
- :mod:`analysis.curves`: learning curves of trainings, their area and CI bands;
- :mod:`analysis.stats`: tests, effect sizes, convergence under censoring, IQM;
- :mod:`analysis.report`: everything in one JSON-able dict, and its tables;
- :mod:`analysis.latex`, :mod:`analysis.figures`, :mod:`analysis.exports`: LaTeX and PNG output;
- :mod:`analysis.commands`: the ``symreward analyze`` and ``symreward inspect`` commands.
"""
