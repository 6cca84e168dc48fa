"""Evaluation: the one evaluator that scores a split (Table II, SPEED / SPEED+ scores,
per-image CSV), used by training-time validation and by ``satpose evaluate``."""

from satpose.evaluation.evaluator import evaluate_labels, true_boxes

__all__ = ["evaluate_labels", "true_boxes"]
