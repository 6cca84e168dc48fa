"""Cheap test objectives (BoTorch's Branin and Hartmann-6) with Optuna search spaces.

Used by the benchmark, the tests, and as ``objective: {kind: python, target:
"satpose.tune.synthetic:branin"}`` to rehearse a storage / worker setup without training.
"""

from __future__ import annotations

import time
from typing import Any


def _problem(name: str):
    from botorch.test_functions import Branin, Hartmann

    if name == "branin":
        return Branin()
    if name == "hartmann6":
        return Hartmann(dim=6)
    raise ValueError(f"unknown synthetic function {name!r}: branin or hartmann6")


def bounds(name: str) -> list[tuple[float, float]]:
    """Per-dimension (low, high) of the function's domain; parameters are x0, x1, ..."""
    b = _problem(name).bounds
    return [(float(lo), float(hi)) for lo, hi in zip(b[0], b[1], strict=True)]


def optimal_value(name: str) -> float:
    """The known global minimum."""
    return float(_problem(name).optimal_value)


def evaluate(name: str, params: dict[str, Any], sleep_s: float = 0.0) -> float:
    """The function at ``params`` (keys x0..x{d-1}); ``sleep_s`` mimics a slow evaluation."""
    import torch

    problem = _problem(name)
    x = torch.tensor([[float(params[f"x{i}"]) for i in range(problem.dim)]], dtype=torch.float64)
    if sleep_s > 0:
        time.sleep(sleep_s)
    return float(problem.evaluate_true(x).item())


def quadratic(params: dict[str, Any], sleep_s: float = 0.0, centre: float = 0.3) -> float:
    """Sum of (value - centre)^2 over all parameters, plus 1 (minimum 1 at the centre);
    pure Python, for rehearsing storages and workers."""
    if sleep_s > 0:
        time.sleep(sleep_s)
    return 1.0 + sum((float(v) - centre) ** 2 for v in params.values())


def branin(params: dict[str, Any], sleep_s: float = 0.0) -> float:
    """Branin on [-5, 10] x [0, 15]; minimum 0.397887 (three optimisers)."""
    return evaluate("branin", params, sleep_s)


def hartmann6(params: dict[str, Any], sleep_s: float = 0.0) -> float:
    """Hartmann-6 on [0, 1]^6; minimum -3.32237."""
    return evaluate("hartmann6", params, sleep_s)
