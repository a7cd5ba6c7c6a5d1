"""Results on disk and on screen: netCDF datasets, summaries, track files, figures.

Imports the layers below it (solve, analysis, model, common).
"""
