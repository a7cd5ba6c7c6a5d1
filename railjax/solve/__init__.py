"""Running the model: run plans and step stability, the integrator, single runs and sweeps.

Chunking, checkpoints and multi-process runs live here too. Imports the layers below it
(analysis, model, common).
"""
