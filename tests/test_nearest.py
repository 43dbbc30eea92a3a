"""The native k-nearest selection (selfdev_torch/predictors/nearest.py) against ``torch.topk``."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
import torch

from selfdev_torch.predictors import nearest as native
from selfdev_torch.predictors.prototype import Prototype
from selfdev_torch.rng import AgentRNG


def kernel():
    built = native.build()
    assert built is not None, "the native kernel did not build (a compiler and ninja are needed)"
    return built


def before(squared: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The search as it was: the rooted distances, then topk."""
    values, index = torch.topk(squared.clone().clamp_min_(0.0).sqrt_(), k, dim=-1, largest=False)
    return values, index


def same(squared: torch.Tensor, k: int) -> int:
    """Asserts the kernel returns topk's values (their bits, signed zeros and all) and indices;
    returns how many rows it left to topk."""
    values, index, back = kernel().nearest(squared.clone(), k)
    want_values, want_index = before(squared, k)
    assert torch.equal(index, want_index)
    assert torch.equal(values, want_values) and torch.equal(values.signbit(), want_values.signbit())
    return back


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 9, 15, 16, 17, 31, 33, 200, 1000])
def test_random_rows_are_topks(dtype, n):
    gen = torch.Generator().manual_seed(n)
    squared = torch.rand(3, 7, n, generator=gen, dtype=dtype) * 2.0 + 1e-3
    for k in range(1, min(n, native.MOST) + 1):
        assert same(squared, k) == 0  # distinct random values: no row left to topk


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_duplicates_go_to_topk_with_its_ties(dtype):
    """Duplicate prototypes (a head standing still) give equal distances: topk breaks the tie."""
    gen = torch.Generator().manual_seed(1)
    squared = torch.rand(4, 5, 200, generator=gen, dtype=dtype) + 0.5
    squared[..., 40:60] = 0.25  # twenty copies of the nearest prototype
    squared[1, :, 150:200:7] = 0.1  # or copies spread across a row's blocks
    assert same(squared, 3) == 20


@pytest.mark.parametrize("at_k", [True, False])
def test_ties_at_the_boundary(at_k):
    """A tie between the k-th and the (k+1)-th smallest changes which index topk gives, so the
    row is topk's; a tie just beyond (the (k+1)-th and (k+2)-th) does not, so the kernel keeps it."""
    row = torch.tensor([0.9, 0.3, 0.5, 0.8, 0.2, 0.7, 0.6, 0.4] * 3)  # 24: a block and a tail
    row[8:] += 1.0
    row[[12, 20]] = torch.tensor([0.4, 0.6]) if at_k else torch.tensor([0.5, 0.6])
    squared = row.expand(2, 3, -1).contiguous()
    assert same(squared, 3) == (6 if at_k else 0)


def test_near_duplicates_and_squares_sharing_one_root():
    """Distinct squares can share a root (1 and the next float both root to 1): topk's order
    decides those rows; near duplicates whose roots differ stay the kernel's."""
    rows = torch.rand(4, 50, generator=torch.Generator().manual_seed(5)) + 2.0
    one, up = torch.tensor(1.0), torch.nextafter(torch.tensor(1.0), torch.tensor(2.0))
    assert torch.sqrt(up) == torch.sqrt(one)
    rows[0, [5, 30]] = torch.stack([up, one])  # the two smallest
    rows[1, [5, 30, 45]] = torch.stack([one, up, torch.tensor(0.5)])  # the 2nd and 3rd
    a = b = torch.tensor(0.3)
    for _ in range(4):
        b = torch.nextafter(b, torch.tensor(1.0))
    assert torch.sqrt(a) != torch.sqrt(b)
    rows[2, [3, 33]] = torch.stack([b, a])  # four floats apart: distinct roots
    c = torch.nextafter(a, torch.tensor(1.0))
    rows[3, [10, 11]] = torch.stack([c, a])  # adjacent: their roots equal or not
    assert same(rows[:, None], 3) == 2 + int(torch.sqrt(a) == torch.sqrt(c))


def test_the_bound_reaches_the_k_plus_first():
    """The (k+1)-th smallest is looked for up to the (k+1)-th smallest lane minimum: here it
    shares its lane with a smaller entry and the k-th's root, so the row must reach topk."""
    row = torch.rand(32, generator=torch.Generator().manual_seed(6)) + 2.0
    one, up = torch.tensor(1.0), torch.nextafter(torch.tensor(1.0), torch.tensor(2.0))
    row[[0, 1, 2, 18]] = torch.stack([torch.tensor(0.5), torch.tensor(0.6), up, one])  # lanes 0, 1, 2, 2
    assert same(row.expand(1, 1, -1).contiguous(), 3) == 1


def test_zeros_from_clamp():
    """Negative squared distances (rounding, at a stored prototype) are clamped to 0 first: one
    zero is kept (its sign too: -0 stays -0, as clamp_min_ keeps it), two are a tie."""
    rows = torch.rand(5, 40, generator=torch.Generator().manual_seed(2)) + 0.5
    rows[0, 7] = -1e-7
    rows[1, 21] = -0.0
    rows[2, [3, 35]] = torch.tensor([-1e-7, -2e-7])  # both 0 once clamped
    rows[3, [1, 38]] = torch.tensor([-0.0, 0.0])
    rows[4, 36] = -3.0  # in the tail, beyond the last full block of 16
    assert same(rows[:, None], 3) == 2


@pytest.mark.parametrize("n", [1, 2, 3])
def test_rows_no_longer_than_k(n):
    """Fewer prototypes than k + 1 (a memory filling up): every one returned, sorted."""
    squared = torch.rand(6, 4, n, generator=torch.Generator().manual_seed(n)) + 0.1
    assert same(squared, n) == 0
    squared[..., 0] = squared[..., -1]
    assert same(squared, n) == (24 if n > 1 else 0)


@pytest.mark.parametrize("column", [0, 15, 16, 31, 39])
def test_nan_and_inf(column):
    """A NaN anywhere (in a vector block or the tail) leaves the row to topk; inf is a distance."""
    rows = torch.rand(3, 40, generator=torch.Generator().manual_seed(column)) + 0.5
    rows[0, column] = math.nan
    rows[1, column] = math.inf
    rows[2, [column, (column + 1) % 40]] = torch.tensor([math.nan, 0.01])
    assert same(rows[:, None], 3) == 2


def test_threads_agree():
    squared = torch.rand(64, 49, 300, generator=torch.Generator().manual_seed(3))
    squared[::3, :, 100:110] = 0.01  # some rows for topk among them
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = kernel().nearest(squared.clone(), 3)
        torch.set_num_threads(2)
        two = kernel().nearest(squared.clone(), 3)
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(one[0], two[0]) and torch.equal(one[1], two[1]) and one[2] == two[2] > 0


def test_search_is_as_before_on_a_memory():
    """Prototype._nearest through the kernel equals the search before it, on a memory holding
    a wandering trajectory and many copies of a still head."""
    gen = torch.Generator().manual_seed(4)
    memory = Prototype(8, 6, 4, AgentRNG.for_population(0, 8), torch.device("cpu"), capacity=300)
    walk = (torch.randn(200, 8, 6, generator=gen) * 0.05).cumsum(0).sigmoid()
    for t in range(300):
        x = walk[min(t, 199)]  # from step 200 on, the head stays still
        memory.learn(x, torch.rand(8, 4, generator=gen), None)
    query = torch.rand(8, 49, 6, generator=gen)
    query[:, :5] = walk[-1][:, None]  # queries at the still head: all its copies tie
    keys = torch.cat([query * -2.0, query.pow(2).sum(-1, keepdim=True), torch.ones(8, 49, 1)], -1)
    squared = torch.bmm(keys, memory.keys[:, : memory.count].mT)
    distance, index = memory._nearest(query)
    want_distance, want_index = before(squared, 3)
    assert torch.equal(distance, want_distance) and torch.equal(index, want_index)
    assert kernel().nearest(squared, 3)[2] >= 8 * 5  # the still head's copies were topk's


def test_cuda_and_other_dtypes_take_topk():
    assert not native._native(torch.rand(2, 3, 10, dtype=torch.float16), 3)
    assert not native._native(torch.rand(2, 10, 3).mT, 3)  # not contiguous
    assert not native._native(torch.rand(2, 3, 10), native.MOST + 1)
    assert native._native(torch.rand(2, 3, 10), 3)
    squared = torch.rand(2, 3, 10, dtype=torch.float16)
    values, index = native.nearest(squared.clone(), 3)
    assert torch.equal(index, before(squared, 3)[1])


@pytest.fixture
def empty_cache(tmp_path, monkeypatch):
    """A cache without the kernel, and the process's look at it forgotten (restored after)."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(native, "_state", {"kernel": None, "look": 0.0, "builder": None})
    native.build_dir().mkdir(parents=True)
    return native.build_dir()


def test_a_failed_build_warns_once_and_topk_serves(empty_cache, monkeypatch):
    def fail(*args, **kwargs):
        raise OSError("no compiler here\nmore lines")

    monkeypatch.setattr("torch.utils.cpp_extension.load_inline", fail)
    with pytest.warns(UserWarning, match=r"^the native prototype search did not build \(no compiler here\)"):
        assert native.build() is None
    squared = torch.rand(4, 49, 100)
    assert torch.equal(native.nearest(squared.clone(), 3)[1], before(squared, 3)[1])  # no warning again
    assert native._state["look"] == math.inf


def test_a_search_starts_a_build_in_the_background_and_does_not_wait(empty_cache, monkeypatch):
    started = []

    class Builder:  # what the run would start: a process building the kernel
        def __init__(self, command, **kwargs):
            started.append(command)
            assert kwargs["start_new_session"]

    monkeypatch.setattr(native.subprocess, "Popen", Builder)
    small, large = torch.rand(1, 49, 100), torch.rand(2, 49, native.NATIVE_FROM // 98 + 1)
    native.nearest(small.clone(), 3)
    assert not started  # below NATIVE_FROM the kernel is not wanted
    values, index = native.nearest(large.clone(), 3)
    assert torch.equal(index, before(large, 3)[1]) and torch.equal(values, before(large, 3)[0])
    assert len(started) == 1 and "build()" in started[0][-1]
    native.nearest(large.clone(), 3)
    assert len(started) == 1  # not looked for again before LOOK_EVERY seconds


def test_a_build_at_work_is_not_waited_for_and_its_kernel_is_taken_once_built(monkeypatch):
    built = kernel()  # in the real cache (built once)
    monkeypatch.setattr(native, "_state", {"kernel": None, "look": 0.0, "builder": None})
    squared = torch.rand(2, 49, native.NATIVE_FROM // 98 + 1)
    with native._lock(native.build_dir(), wait=True):  # as while another process builds
        values, index = native.nearest(squared.clone(), 3)
        assert native._state["kernel"] is None and native._state["builder"] is None
    assert torch.equal(index, before(squared, 3)[1]) and torch.equal(values, before(squared, 3)[0])
    native._state["look"] = 0.0  # LOOK_EVERY seconds later
    values, index = native.nearest(squared.clone(), 3)
    assert native._state["kernel"] is not None and native._state["kernel"].nearest is built.nearest
    assert torch.equal(index, before(squared, 3)[1]) and torch.equal(values, before(squared, 3)[0])


def test_a_killed_build_blocks_no_later_one(empty_cache):
    """A builder killed halfway lets go of its flock, and load_inline's lock file it left is removed."""
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD.format(folder=str(empty_cache))], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with native._lock(empty_cache, wait=False) as held:
            assert not held  # the build at work
    finally:
        holder.kill()
        holder.communicate()
    assert (empty_cache / "lock").exists()
    with native._lock(empty_cache, wait=False) as held:
        assert held and not (empty_cache / "lock").exists()


HOLD = """
import fcntl, pathlib, time
folder = pathlib.Path({folder!r})
handle = open(folder / "selfdev.lock", "w")
fcntl.flock(handle, fcntl.LOCK_EX)
(folder / "lock").write_text("")  # load_inline's, as a build makes it
print("held", flush=True)
time.sleep(60)
"""


@pytest.mark.slow
def test_a_real_build_in_the_background_serves_the_searches_once_done(empty_cache):
    squared = torch.rand(4, 49, 300)
    native.nearest(squared.clone(), 3)
    builder = native._state["builder"]
    assert builder is not None and builder.wait(timeout=600) == 0, (empty_cache / "build.log").read_text()
    native._state["look"] = 0.0
    values, index = native.nearest(squared.clone(), 3)
    assert native._state["kernel"] is not None
    assert torch.equal(index, before(squared, 3)[1]) and torch.equal(values, before(squared, 3)[0])


def test_a_cache_that_cannot_be_written_warns_once_and_topk_serves(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("")  # the cache's parent a file: no folder can be made there
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocked))
    monkeypatch.setattr(native, "_state", {"kernel": None, "look": 0.0, "builder": None})
    squared = torch.rand(2, 49, native.NATIVE_FROM // 98 + 1)
    with pytest.warns(UserWarning, match=r"^the native prototype search is not built"):
        values, index = native.nearest(squared.clone(), 3)
    assert torch.equal(index, before(squared, 3)[1]) and torch.equal(values, before(squared, 3)[0])
    assert native._state["look"] == math.inf
