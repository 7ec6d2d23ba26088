"""Policies that can be evaluated in the simulated tasks (defined in :mod:`tavi.envs.rollout`)."""

from ..envs.rollout import ExpertPolicy, OpenLoopPolicy, Policy

__all__ = ["ExpertPolicy", "OpenLoopPolicy", "Policy"]
