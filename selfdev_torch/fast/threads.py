"""``threads`` as a ceiling: the loop keeps whichever of 1 and ``threads`` intra-op threads is
faster, timed on its own steps, so that ``threads=2`` is never slower than ``threads=1``.

Why: the per-step tensors are small, and an intra-op parallel region waits for its slowest
thread. On a busy machine a thread is often descheduled, and 2 threads ran 4-6x slower than 1
(README "Speed"); on an idle one, a large population gains from them. The load changes during a
run, so the choice is timed again every ``every`` steps. The numbers do not depend on it: every
op of the step splits its work over rows, never inside a sum (tests/test_fast.py checks 1 and 2
threads give the same trajectory).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from statistics import median
from typing import TypeVar

import torch

T = TypeVar("T")


class ThreadTuner:
    """Times ``trial`` steps with each thread count every ``every`` steps; keeps the faster.

    Args:
        threads: the most threads to use (the run's ``threads``); 1 turns the tuner off.
        every: steps between trials.
        trial: steps timed with each count (their median counts, so one slow step does not).
        clock: seconds, for tests.
    """

    def __init__(
        self,
        threads: int,
        every: int = 500,
        trial: int = 3,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.choices = (threads, 1) if threads > 1 else (1,)
        self.every, self.trial, self.clock = max(every, 2 * trial), trial, clock
        self.times: list[list[float]] = [[] for _ in self.choices]
        self.chosen = threads
        self.steps = 0  # steps run through the tuner

    def step(self, step: Callable[[], T]) -> T:
        """Runs ``step()`` with the thread count of this point of the schedule: a trial of each
        count when the tuner starts and every ``every`` steps after, the faster count between."""
        phase = self.steps % self.every
        self.steps += 1
        slot = phase // self.trial
        if len(self.choices) == 1 or slot >= len(self.choices):
            return step()
        torch.set_num_threads(self.choices[slot])
        began = self.clock()
        result = step()
        self.times[slot].append(self.clock() - began)
        if phase == len(self.choices) * self.trial - 1:  # the trial's last step
            medians = [median(times) for times in self.times]
            self.chosen = self.choices[medians.index(min(medians))]
            self.times = [[] for _ in self.choices]
            torch.set_num_threads(self.chosen)
        return result
