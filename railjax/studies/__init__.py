"""Studies built on sweeps: whole-sweep assessment, tuning, identification, the paper study.

The top layer of the library under the command line and the :mod:`railjax` facade.
"""
