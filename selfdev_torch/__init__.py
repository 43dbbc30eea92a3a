"""selfdev_torch: Kaplan & Oudeyer's self-developing device, for populations of agents, in PyTorch."""

__version__ = "0.1.0"
