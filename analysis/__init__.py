"""Analysis of a symreward store: it reads the SQLite store only (never the training code).

Modules, one job each:

- :mod:`analysis.load`: open a store read-only and take one consistent snapshot;
- :mod:`analysis.expressions`: parsed/simplified forms, the best distinct expressions;
- :mod:`analysis.semantics`: outputs on fixed probe states, behavioural distances;
- :mod:`analysis.clustering`: clusters by behaviour and by tree edit distance;
- :mod:`analysis.diversity`: per-generation diversity and bloat;
- :mod:`analysis.curves`: learning curves of trainings, their area and CI bands;
- :mod:`analysis.stats`: tests, effect sizes, convergence under censoring, IQM;
- :mod:`analysis.baselines`, :mod:`analysis.pareto`, :mod:`analysis.selection`,
  :mod:`analysis.validity`, :mod:`analysis.controls`: the unshaped baseline beside each run,
  size / fitness fronts, the winner's curse, experiment V's fitness validity, the reward-scale
  controls;
- :mod:`analysis.grouping`, :mod:`analysis.comparisons`, :mod:`analysis.settings`: groups and
  their families, how they are compared and corrected, and named by their settings;
- :mod:`analysis.report`: everything in one JSON-able dict, composed of
  :mod:`analysis.search_report` (runs, :mod:`analysis.best` expressions and clusters, baseline,
  fronts, diversity) and :mod:`analysis.stats_report` (:mod:`analysis.evolution`,
  :mod:`analysis.training` over :mod:`analysis.measures` and
  :mod:`analysis.training_comparisons`, validity, selection);
- :mod:`analysis.tables`: every exported table declared once (:mod:`analysis.table_spec`;
  :mod:`analysis.table_search`, :mod:`analysis.table_stats`, :mod:`analysis.table_validity`,
  their cells in :mod:`analysis.table_cells`), rendered for the terminal and for LaTeX;
- :mod:`analysis.latex`, :mod:`analysis.figures`, :mod:`analysis.exports`: LaTeX and PNG output
  (the figures of :mod:`analysis.search_figures` and :mod:`analysis.training_figures`);
- :mod:`analysis.commands`: the ``symreward analyze`` and ``symreward inspect`` commands
  (:mod:`analysis.inspection`: what inspect shows).
"""
