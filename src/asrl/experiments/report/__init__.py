"""``asrl report``: a sweep folder -> ``report.md`` and PNG figures (the paper's Figs 1-3, tables,
and a verdict on each of the paper's claims with the interval it rests on).

- ``load``: the run folders, damaged ones named and skipped;
- ``claims``: per-env statistics and the claims under the paper's view and the all-seeds view;
- ``figures``: the learning curves and ASR's weights;
- ``markdown``: ``report.md`` itself (its definitions are ``markdown.DEFINITIONS``).
"""

from asrl.experiments.report.claims import VIEWS, Claim, MethodStats, claims, summarise_env
from asrl.experiments.report.figures import plot_curves, plot_weights
from asrl.experiments.report.load import Run, load_runs, load_runs_checked
from asrl.experiments.report.markdown import DEFINITIONS, env_table, summary_json, write_report

__all__ = ["DEFINITIONS", "VIEWS", "Claim", "MethodStats", "Run", "claims", "env_table",
           "load_runs", "load_runs_checked", "plot_curves", "plot_weights", "summarise_env",
           "summary_json", "write_report"]  # fmt: skip
