"""selfdev_torch: Kaplan & Oudeyer's self-developing device, for populations of agents, in PyTorch."""

from selfdev_torch.runs import Run, load_run

__version__ = "0.1.0"

__all__ = ["Run", "load_run"]
