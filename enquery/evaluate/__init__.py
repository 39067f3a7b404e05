"""Evaluation: metrics as pure functions over trajectories, and the evaluation runner."""

from enquery.evaluate.metrics import EvaluationResult, summarize

__all__ = ["EvaluationResult", "summarize"]
