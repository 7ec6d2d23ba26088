"""Evaluation: run policies at fixed or random placements, count successes, write videos."""

from .evaluate import Episode, EvalResult, evaluate, run_episode
from .policies import ExpertPolicy, OpenLoopPolicy, Policy

__all__ = ["Episode", "EvalResult", "ExpertPolicy", "OpenLoopPolicy", "Policy", "evaluate", "run_episode"]
