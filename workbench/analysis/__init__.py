"""Analysis of the digital adaptive controller (Sections 4, 7 and 10 of the chapter).

* :mod:`.conditions`  design conditions (55)-(57) and the Euclidean contraction Q (21) needs
* :mod:`.bounds`      prediction-error bounds (17)-(20), as printed and corrected
* :mod:`.residual`    the residual set B_0* of (51)-(54) along a run
* :mod:`.sweep`       stability maps over (h, T_d), resumable, one result file per case
* :mod:`.influence`   designed experiment ranking the influence variables (Section 1, 10)
* :mod:`.maps`        figures drawn from saved sweep/influence records only
"""
