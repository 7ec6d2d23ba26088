"""The paper's experiments, one command each (``tavi experiment NAME``): grids of runs on Ray, tables beside the
paper's numbers, plots and a report."""

from .grid import ExperimentResult, RunSpec, run_experiment, run_spec
from .specs import EXPERIMENTS, PAPER, grid

__all__ = ["EXPERIMENTS", "PAPER", "ExperimentResult", "RunSpec", "grid", "run_experiment", "run_spec"]
