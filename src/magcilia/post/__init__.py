"""Post-processing: every figure, snapshot picture, particle path and animation.

Everything here reads files a run or a sweep wrote (``results.nc``, ``study.nc``,
``fields/*.vtu``); nothing runs a simulation.

* :mod:`.run_figures` -- flux, tip paths and shapes of one run; a static shape;
* :mod:`.study_figures` -- net flow, effectiveness, ``Q_p``, ``Q_n`` of a study, its table;
* :mod:`.flow` -- field snapshots, fluid particle paths, animations.
"""
