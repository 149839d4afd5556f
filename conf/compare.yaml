# `qnav compare`: a table of runs from MLflow's search_runs (experiments, filter, tags, sweep or run ids),
# printed and written as CSV and Markdown, with a PNG of the chosen metrics.
defaults:
  - compare_schema
  - hydra: default
  - _self_
