# The report experiment (python -m d2coplan.evaluate experiment=report).
defaults:
  - report_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

kind: report  # experiment module d2coplan.experiments.report
title: D2CoPlan reproduction report  # first line of REPORT.md
docs_dir: null  # also copy REPORT.md and figures/ into this folder (relative: launch dir), e.g. docs
cache_dir: null  # checkpoint cache root (null: data.cache_dir); planners in <root>/planners
