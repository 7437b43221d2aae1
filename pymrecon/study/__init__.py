"""Studies: many whole reconstructions at once, on a Dask cluster.

A study file (:mod:`pymrecon.study.spec`) names scenarios, seeds and, optionally,
distributions of inputs (the road's friction, the masses, ...) to sample. The draws are made
once, here, from the study's seed (:mod:`pymrecon.study.plan`); each task is one
reconstruction of one scenario at one draw with one seed (:mod:`pymrecon.study.task`), run
on a Dask worker and saved as it finishes (:mod:`pymrecon.study.runner`), so a study resumes
after any interruption and gives the same results whatever runs it. The summary
(:mod:`pymrecon.study.summary`) sets each speed's spread across the draws beside its
posterior interval, with Sobol indices (SALib) where asked for.
"""
