"""selfdev_torch: Kaplan & Oudeyer's self-developing device, for populations of agents, in PyTorch."""

import os

# MKL's batched matrix product (torch.bmm with two or more agents) and its plain one (one agent)
# round differently on some CPUs (measured on an AVX2 AMD EPYC: a (6, 64) @ (64, 5) product
# differs in 296 of 300 draws), which would break "agent i of a population equals seed s + i
# alone". MKL's strict reproducible mode makes them agree (0 of 300) at no measured cost; MKL
# reads it at its first product, so it is set before torch runs one (a value of the user's stays).
os.environ.setdefault("MKL_CBWR", "AUTO,STRICT")

# transparent huge pages for torch's CPU buffers of 2 MB or more (c10 madvises them when this is
# set, read at its first such allocation, so set on import; a value of the user's stays): at 1,024
# agents the replay batches are ~150 MB allocated, page-faulted in and freed at every step, their
# rows gathered from ~150 MB of rings at random; with 4 KB pages the compiled training graph
# measured 1.27-1.30x slower (docs/speed.md). The same numbers: only the pages change
os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

from selfdev_torch.runs import Run, load_run  # noqa: E402

__version__ = "0.1.0"

__all__ = ["Run", "load_run"]
