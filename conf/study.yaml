# `qnav study`: a question put to the platform (a study of conf/study/), answered on report seeds with the paired
# test of docs/metrics.md: every arm's training seeds trained (any launcher), every brain and baseline evaluated on
# the same worlds, a report (tables, CSVs, learning curves, a scatter) in an MLflow parent run. A rerun resumes it.
defaults:
  - study_schema
  - hydra: default
  - tracking: default
  - study: dynamic
  - _self_

hydra:
  run:
    dir: outputs/study/${study.name}  # fixed, so that a rerun finds and resumes the study
