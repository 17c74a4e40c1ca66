"""Simulation workers: evaluators that turn batches of controls into results.

``InProcessEvaluator`` (this process) and ``RayEvaluator`` (a pool of warm Ray
actors) share the :class:`~workers.evaluator.Evaluator` contract;
``make_evaluator`` builds either from a run configuration's specs.
"""

from workers.evaluator import BatchResult, Evaluator, InProcessEvaluator
from workers.factory import make_evaluator

__all__ = ["BatchResult", "Evaluator", "InProcessEvaluator", "make_evaluator"]
