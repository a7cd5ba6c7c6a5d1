"""Analysis of the model and its outputs: modes, critical speed, spectra, statistics, standards.

EN 12299 comfort and EN 14363 safety come in two forms: on a stored series
(:mod:`~railjax.analysis.series_assessment`) and inside the time loop at constant memory
(:mod:`~railjax.analysis.loop_assessment`). Imports :mod:`railjax.model` and :mod:`railjax.common`.
"""
