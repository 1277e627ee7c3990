"""Analysis of run folders: metrics (tracking, power, computation time), the Eq. 7-8 t-statistic, Table 2."""
