"""``threads`` as a ceiling: the loop uses 1 or ``threads`` intra-op threads, whichever is faster
now, so that ``threads=2`` is never slower than ``threads=1``.

Why: the per-step tensors are small, and an intra-op parallel region waits for its slowest
thread. On a busy machine a thread is often descheduled for a time slice: with 2 threads on
the busy 2-core development machine, one agent's step of the default loop took 30-60 ms
instead of 1 ms, and 256 agents' steps ran 3x slower. So:

- while the machine is full (1-minute load average at least its cores), one thread, untimed;
- otherwise a trial: a few steps with one thread (if they are shorter than ``MIN_PARALLEL_S``,
  one thread is kept at once), then with ``threads``, stopped at its first
  step if that one is already slower than the one-thread steps; the faster count is kept;
- the trial comes again after ``every`` steps, twice as long after each trial one thread won,
  and at once when the steps since have grown ``GROWTH`` times slower than the trial's: a
  prototype memory fills as a run goes, so a trial at its first steps, on an empty memory,
  says little about its later ones (one thread won there, and a 256-agent run kept one thread
  to its end: half the benchmark's speed, which timed its trial at step 20).

The compiled neural step (``compile=true``) has its graphs compiled for both counts in its first
step (lanes) or caps it at one thread (GRU, LSTM); fast/neural.py's ``threads_of`` says why.

The numbers do not depend on the choice: every op of the step splits its work over rows, never
inside a sum (tests/test_fast.py checks 1 and 2 threads give the same trajectory).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from statistics import median
from typing import TypeVar

import torch

T = TypeVar("T")
GROWTH = 2.0  # a step this many times slower than at the last trial calls a new one
# A one-thread step shorter than this is not timed with more threads: it is some hundreds of
# small ops, and each op's parallel region costs more to open than its split saves (one
# agent's default step, ~1 ms on the quiet machine, took 30-60 ms with 2 threads on the busy
# one, so the single two-thread step of each trial cost a 300-step run about a tenth).
MIN_PARALLEL_S = 0.002


def machine_is_full() -> bool:
    """The 1-minute load average is at least the number of cores (False where unknown)."""
    try:
        return os.getloadavg()[0] >= (os.cpu_count() or 1)
    except OSError:
        return False


class ThreadTuner:
    """Chooses 1 or ``threads`` intra-op threads for each step (see the module's doc).

    Args:
        threads: the most threads to use (the run's ``threads``); 1 turns the tuner off.
        every: steps before the next trial; doubled after each trial one thread won, up to
            ``32 * every``.
        trial: steps timed with each count (their median counts, so one slow step does not).
        clock: seconds; full: whether the machine is full now; both for tests.
        min_parallel: one-thread steps (their median) shorter than this many seconds keep one
            thread without a timed step with more.
    """

    def __init__(
        self,
        threads: int,
        every: int = 500,
        trial: int = 3,
        clock: Callable[[], float] = time.perf_counter,
        full: Callable[[], bool] = machine_is_full,
        min_parallel: float = MIN_PARALLEL_S,
    ) -> None:
        self.threads, self.every, self.trial, self.min_parallel = threads, every, trial, min_parallel
        self.clock, self.full = clock, full
        self.wait, self.interval = 0, every  # steps until the next trial; the next wait
        self.single: list[float] = []  # the trial's one-thread step times
        self.multi: list[float] = []  # its `threads` step times
        self.chosen = 1
        self.reference: float | None = None  # the chosen count's step time at the last trial
        self.recent: list[float] = []  # the last steps' times since

    @classmethod
    def capped(cls, threads: int, most: int | None) -> ThreadTuner:
        """The tuner of a run of ``threads`` whose step uses at most ``most`` (None: no cap of its
        own); the cap is set at once, so that the step's first call (a compile) runs under it."""
        if most is not None and most < threads:
            threads = most
            torch.set_num_threads(most)
        return cls(threads)

    def step(self, step: Callable[[], T]) -> T:
        """Runs ``step()`` with the thread count of this point of the schedule."""
        if self.threads == 1:
            return step()
        if self.wait > 0:
            self.wait -= 1
            began = self.clock()
            result = step()
            self._watch(self.clock() - began)
            return result
        if not self.single and self.full():
            self.reference = None  # untimed: the next trial comes on the schedule
            self._keep(1)
            return step()
        timing = self.single if len(self.single) < self.trial else self.multi
        if timing is self.multi and median(self.single) < self.min_parallel:
            self.reference = median(self.single)  # too short a step to split: one thread
            self._keep(1)
            return step()
        torch.set_num_threads(1 if timing is self.single else self.threads)
        began = self.clock()
        result = step()
        timing.append(self.clock() - began)
        if timing is self.multi:
            hopeless = min(self.multi) >= median(self.single)  # its best step is already slower
            if hopeless or len(self.multi) == self.trial:
                won = not hopeless and median(self.multi) < median(self.single)
                self.reference = median(self.multi if won else self.single)
                self._keep(self.threads if won else 1)
        return result

    def _watch(self, seconds: float) -> None:
        """Calls a trial now if the last ``trial`` steps were all ``GROWTH`` times slower than
        the chosen count's at the last trial (one slow step, a descheduling, does not)."""
        if self.reference is None:
            return
        self.recent = [*self.recent[-(self.trial - 1) :], seconds]
        if len(self.recent) == self.trial and min(self.recent) > GROWTH * self.reference:
            self.wait, self.interval, self.recent = 0, self.every, []

    def _keep(self, threads: int) -> None:
        """Uses ``threads`` until the next trial."""
        self.chosen, self.single, self.multi, self.recent = threads, [], [], []
        self.interval = self.every if threads > 1 else self.interval
        self.wait = self.interval
        if threads == 1:
            self.interval = min(2 * self.interval, 32 * self.every)
        torch.set_num_threads(threads)
