"""Evaluation and inference: ``evaluate`` (Table II, SPEED scores, per-image CSV),
``predict`` (the detector + pose pipeline, :class:`~satpose.evaluation.predict.Predictor`),
reports, figures and export. Submodules import torch only when used."""
