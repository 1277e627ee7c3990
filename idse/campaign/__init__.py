"""Robustness and scheme-comparison campaigns: a typed campaign file expanded into trials, run on local
processes or a Dask cluster, one result file per trial (resumable), a table and plots per metric and level."""
