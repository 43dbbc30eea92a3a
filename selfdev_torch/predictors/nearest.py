"""The k smallest rooted distances of each row, by a native selection kernel (docs/speed.md).

:func:`nearest` returns what ``torch.topk(squared.clamp_min_(0).sqrt_(), k, largest=False)``
returns, bit for bit: per row the kernel keeps the ``k + 1`` smallest squared distances (and
their indices) by insertion, offered only the entries under a bound that a first, vectorised
pass finds, and roots those only, by torch's own ``sqrt_``. Where their roots are all distinct
and the row holds no NaN, the ``k`` smallest rooted distances are unique, so they and their
order are ``topk``'s (the root is monotone: every other distance roots to at least the
``(k + 1)``-th). Any other row (equal roots among them, from duplicate prototypes where a head
stays still or distinct squares sharing one root; a NaN) is rooted in full and done by
``torch.topk``, so ties are broken as ``topk`` breaks them. The kernel runs over rows with
torch's threads (``at::parallel_for``).

It is built once per torch install, Python, machine and source, into
``$XDG_CACHE_HOME/selfdev_torch/extensions`` (``~/.cache/...``), by a process of its own
(:func:`build`) that the first search of at least
:data:`NATIVE_FROM` distances starts: a build takes 30-60 s, and no run waits for it (until it
ends, ``topk`` serves, with the same results); the build folder's lock is an ``flock``, which
the system releases when its holder dies, so a build killed halfway leaves nothing that blocks
the next. Where it cannot be built (no compiler) one warning says so and ``torch.topk`` serves;
CUDA tensors, other dtypes and small searches always take ``topk``.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import platform
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import torch

from selfdev_torch.types import Tensor

try:  # the build folder's lock
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: topk serves
    fcntl = None  # type: ignore[assignment]

MOST = 8  # the kernel's largest k (its k + 1 smallest live in registers); beyond, topk
# the fewest distances a search hands the kernel: below, a run never loads it (one agent's first
# 167 steps; one row of its learns): topk of (1, 49, 200) took 33 us, the kernel 16; of
# (1, 49, 50) 15 and 14; of (1, 1, 200) 7.2 and 7.4 (one thread, 2026-12-22, docs/speed.md)
NATIVE_FROM = 8192
LOOK_EVERY = 5.0  # seconds between two looks for the end of a build in the background
NAME = "selfdev_nearest"

SOURCE = r"""
#include <torch/extension.h>
#include <ATen/Parallel.h>
#include <algorithm>
#include <limits>
#if defined(__SSE2__)
#include <immintrin.h>
#endif

template <typename T, int K1>
struct Kept {  // the K1 smallest entries offered, ascending; the earlier column first among equals
  T value[K1];
  int64_t column[K1];
  Kept() {
    for (int i = 0; i < K1; ++i) { value[i] = std::numeric_limits<T>::infinity(); column[i] = -1; }
  }
  void offer(T v, int64_t c) {
    if (!(v < value[K1 - 1])) return;
    int p = K1 - 1;
    for (; p > 0 && v < value[p - 1]; --p) { value[p] = value[p - 1]; column[p] = column[p - 1]; }
    value[p] = v;
    column[p] = c;
  }
};

// Kept's K1 smallest of row[0, n), or false where the row holds a NaN: every entry offered.
template <typename T, int K1>
static bool scan(const T* row, int64_t n, Kept<T, K1>& kept) {
  for (int64_t j = 0; j < n; ++j) {
    if (row[j] != row[j]) return false;
    kept.offer(row[j], j);
  }
  return true;
}

#if defined(__SSE2__)
static inline int below(const float* at, __m128 bound) {  // a bit for each of 16 entries <= bound
  const int a = _mm_movemask_ps(_mm_cmple_ps(_mm_loadu_ps(at), bound));
  const int b = _mm_movemask_ps(_mm_cmple_ps(_mm_loadu_ps(at + 4), bound));
  const int c = _mm_movemask_ps(_mm_cmple_ps(_mm_loadu_ps(at + 8), bound));
  const int d = _mm_movemask_ps(_mm_cmple_ps(_mm_loadu_ps(at + 12), bound));
  return a | b << 4 | c << 8 | d << 12;
}

// scan's result by two passes, most of a row offered to no one (SSE2, in every x86-64): the
// minima of 16 interleaved lanes are 16 distinct entries, so their K1-th smallest bounds the
// row's K1-th smallest from above; then only the entries up to that bound are offered, in order.
template <int K1>
static bool scan(const float* row, int64_t n, Kept<float, K1>& kept) {
  const __m128 inf = _mm_set1_ps(std::numeric_limits<float>::infinity());
  __m128 m0 = inf, m1 = inf, m2 = inf, m3 = inf, nan = _mm_setzero_ps();
  int64_t j = 0;
  for (; j + 16 <= n; j += 16) {
    const __m128 a = _mm_loadu_ps(row + j), b = _mm_loadu_ps(row + j + 4);
    const __m128 c = _mm_loadu_ps(row + j + 8), d = _mm_loadu_ps(row + j + 12);
    nan = _mm_or_ps(nan, _mm_or_ps(_mm_cmpunord_ps(a, b), _mm_cmpunord_ps(c, d)));
    m0 = _mm_min_ps(m0, a), m1 = _mm_min_ps(m1, b), m2 = _mm_min_ps(m2, c), m3 = _mm_min_ps(m3, d);
  }
  if (_mm_movemask_ps(nan)) return false;
  float lane[16];
  _mm_storeu_ps(lane, m0), _mm_storeu_ps(lane + 4, m1);
  _mm_storeu_ps(lane + 8, m2), _mm_storeu_ps(lane + 12, m3);
  for (int64_t l = 0; j + l < n; ++l) {
    if (row[j + l] != row[j + l]) return false;
    lane[l] = std::min(lane[l], row[j + l]);
  }
  float low[K1];  // the K1 smallest lane minima, by a branchless bubble (their order is random)
  std::fill(low, low + K1, std::numeric_limits<float>::infinity());
  for (float v : lane)
    for (int i = 0; i < K1; ++i) {
      const float lo = std::min(low[i], v);
      v = std::max(low[i], v);
      low[i] = lo;
    }
  const float bound = low[K1 - 1];
  for (j = 0; j + 16 <= n; j += 16)
    for (int hit = below(row + j, _mm_set1_ps(bound)); hit; hit &= hit - 1)
      kept.offer(row[j + __builtin_ctz(hit)], j + __builtin_ctz(hit));
  for (; j < n; ++j) if (row[j] <= bound) kept.offer(row[j], j);
  return true;
}
#endif

// The K1 smallest of row[0, n) into best[0, K1) ascending, clamped at 0 as clamp_min_(0)
// clamps (-0 stays -0; clamping after selecting selects the same, as it keeps the order), and
// their columns into at (the first n where n < K1); false where the row holds a NaN.
template <typename T, int K1>
static bool smallest(const T* row, int64_t n, T* best, int64_t* at) {
  Kept<T, K1> kept;
  if (!scan(row, n, kept)) return false;
  for (int64_t i = 0; i < K1 && i < n; ++i) {
    best[i] = kept.value[i] < 0 ? T(0) : kept.value[i];
    at[i] = kept.column[i];
  }
  return true;
}

template <typename T, int K1>
static void select_rows(const at::Tensor& squared, at::Tensor& best, at::Tensor& col, at::Tensor& ok) {
  const int64_t rows = squared.size(0), n = squared.size(1), m = best.size(1);
  const T* data = squared.data_ptr<T>();
  T* kept = best.data_ptr<T>();
  int64_t* where = col.data_ptr<int64_t>();
  bool* fine = ok.data_ptr<bool>();
  const int64_t grain = std::max<int64_t>(1, 32768 / std::max<int64_t>(n, 1));
  at::parallel_for(0, rows, grain, [&](int64_t begin, int64_t end) {
    for (int64_t r = begin; r < end; ++r)
      fine[r] = smallest<T, K1>(data + r * n, n, kept + r * m, where + r * m);
  });
}

template <typename T>
static void dispatch(int64_t k, const at::Tensor& s, at::Tensor& b, at::Tensor& a, at::Tensor& o) {
  switch (k) {
    case 1: return select_rows<T, 2>(s, b, a, o);
    case 2: return select_rows<T, 3>(s, b, a, o);
    case 3: return select_rows<T, 4>(s, b, a, o);
    case 4: return select_rows<T, 5>(s, b, a, o);
    case 5: return select_rows<T, 6>(s, b, a, o);
    case 6: return select_rows<T, 7>(s, b, a, o);
    case 7: return select_rows<T, 8>(s, b, a, o);
    default: return select_rows<T, 9>(s, b, a, o);
  }
}

// Whether each row's m roots are strictly ascending (so its k smallest are unique), with ok.
template <typename T>
static int64_t check(const at::Tensor& root, at::Tensor& ok) {
  const int64_t rows = root.size(0), m = root.size(1);
  const T* r = root.data_ptr<T>();
  bool* fine = ok.data_ptr<bool>();
  int64_t back = 0;
  for (int64_t i = 0; i < rows; ++i, r += m) {
    for (int64_t j = 0; fine[i] && j + 1 < m; ++j) fine[i] = r[j] < r[j + 1];
    back += !fine[i];
  }
  return back;
}

// squared (..., n), contiguous, float or double, 1 <= k <= min(n, 8): the values and indices
// of topk(squared.clamp_min_(0).sqrt_(), k, largest=False), and how many rows topk did.
std::tuple<at::Tensor, at::Tensor, int64_t> nearest(const at::Tensor& squared, int64_t k) {
  const int64_t n = squared.size(-1), m = std::min<int64_t>(k + 1, n);
  const auto flat = squared.view({-1, n});
  auto best = at::empty({flat.size(0), m}, squared.options());
  auto col = at::empty({flat.size(0), m}, squared.options().dtype(at::kLong));
  auto ok = at::empty({flat.size(0)}, squared.options().dtype(at::kBool));
  const bool wide = squared.scalar_type() == at::kDouble;
  wide ? dispatch<double>(k, flat, best, col, ok) : dispatch<float>(k, flat, best, col, ok);
  // torch's own root (MKL's where torch has it, not always the correctly rounded one), which
  // gives each value the same bits wherever it stands in a tensor
  const auto root = best.sqrt_();
  const int64_t back = wide ? check<double>(root, ok) : check<float>(root, ok);
  auto values = m == k ? root : root.narrow(1, 0, k).contiguous();
  auto indices = m == k ? col : col.narrow(1, 0, k).contiguous();
  if (back > 0) {  // rooted in full, as before, and left to topk: its ties, its order
    const auto rows = at::nonzero(ok.logical_not()).view({-1});
    const auto rooted = flat.index_select(0, rows).clamp_min_(0).sqrt_();
    const auto [v, i] = at::topk(rooted, k, -1, /*largest=*/false, /*sorted=*/true);
    values.index_copy_(0, rows, v);
    indices.index_copy_(0, rows, i);
  }
  auto shape = squared.sizes().vec();
  shape.back() = k;
  return {values.view(shape), indices.view(shape), back};
}
"""


def nearest(squared: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """``torch.topk(squared.clamp_min_(0).sqrt_(), k, dim=-1, largest=False)`` of squared distances
    ``(..., n)`` (``k <= n``), bit for bit: the native kernel where it serves, else that."""
    large = squared.numel() >= NATIVE_FROM and fcntl is not None
    kernel = _loaded() if large and _native(squared, k) else None
    if kernel is None:
        return tuple(torch.topk(squared.clamp_min_(0.0).sqrt_(), k, dim=-1, largest=False))  # type: ignore[return-value]
    values, index, _ = kernel.nearest(squared, k)
    return values, index


def _native(squared: Tensor, k: int) -> bool:
    """Whether the kernel takes these distances: on CPU, float or double, contiguous, k ≤ MOST."""
    laid_out = squared.dim() > 0 and squared.is_contiguous() and 1 <= k <= min(MOST, squared.shape[-1])
    return squared.device.type == "cpu" and squared.dtype in (torch.float32, torch.float64) and laid_out


_state: dict = {"kernel": None, "look": 0.0, "builder": None}  # the process's kernel, its next look


def _loaded() -> ModuleType | None:
    """The kernel where it is built, else None: a build started in the background (module doc),
    looked for again :data:`LOOK_EVERY` seconds later."""
    if _state["kernel"] is None and time.monotonic() >= _state["look"]:
        _state["look"] = time.monotonic() + LOOK_EVERY
        try:
            _state["kernel"] = _look()
        except OSError as error:  # a cache that cannot be written, no process to start: topk serves
            warnings.warn(
                f"the native prototype search is not built ({error}); using torch.topk", stacklevel=3
            )
            _state["look"] = float("inf")
    return _state["kernel"]


def _look() -> ModuleType | None:
    """The built kernel, imported; else None, a builder started where none is at work, or where
    the build failed one warning (and no more looks)."""
    folder = build_dir()
    with _lock(folder, wait=False) as held:
        failed = folder / "failed"
        if held and failed.exists():
            why = failed.read_text().strip() or "no reason recorded"
            warnings.warn(
                f"the native prototype search did not build ({why}); using torch.topk "
                f"(remove {folder} to build it again)",
                stacklevel=4,
            )
            _state["look"] = float("inf")
        elif held and (folder / f"{NAME}.so").exists():
            return _import(folder)
        elif held:  # not built: a process of its own builds it, after this lock is let go
            command = [sys.executable, "-c", f"import {__name__} as n; n.build()"]
            with open(folder / "build.log", "wb") as log:
                _state["builder"] = subprocess.Popen(
                    command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
                )
    return None


def build() -> ModuleType | None:
    """Builds the kernel here, waiting for a build at work elsewhere (the builder's work; the
    tests call it); returns it, or None where it cannot be built (the reason kept in the folder)."""
    folder = build_dir()
    with _lock(folder, wait=True):
        if not (folder / f"{NAME}.so").exists() and not (folder / "failed").exists():
            try:
                _compile(folder)
            except Exception as error:  # no compiler, no ninja, a failed build: topk serves
                why = (str(error).strip().splitlines() or [type(error).__name__])[0]
                (folder / "failed").write_text(why + "\n")
    _state["look"] = 0.0
    return _loaded()


def _compile(folder: Path) -> None:
    """``load_inline``'s build of :data:`SOURCE` in ``folder``, with pip's ``ninja``."""
    from torch.utils.cpp_extension import load_inline

    path = os.environ.get("PATH", "")
    try:  # torch runs `ninja` from PATH: the venv's (pip's ninja) first, found unactivated too
        os.environ["PATH"] = os.pathsep.join(filter(None, [_ninja_dir(), path]))
        load_inline(
            NAME,
            SOURCE,
            functions=["nearest"],
            extra_cflags=["-O3", "-fopenmp"],  # OpenMP: at::parallel_for is inlined here
            extra_ldflags=["-fopenmp"],
            build_directory=str(folder),
            verbose=False,
        )
    finally:
        os.environ["PATH"] = path


def _import(folder: Path) -> ModuleType | None:
    """The built module, imported from its file (what ``load_inline`` does once its ``ninja``
    finds it built, without running ``ninja``); None, with one warning, where that fails."""
    try:
        spec = importlib.util.spec_from_file_location(NAME, folder / f"{NAME}.so")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    except Exception as error:
        warnings.warn(f"the native prototype search did not load ({error}); using torch.topk", stacklevel=5)
        _state["look"] = float("inf")
        return None


@contextlib.contextmanager
def _lock(folder: Path, wait: bool) -> Iterator[bool]:
    """The build folder's own lock (``flock``: let go by the system when its holder dies), and
    whether it was taken. Its holder removes ``load_inline``'s lock file, stale where it is found:
    every build runs under this lock, and a killed build leaves that file, on which later
    ``load_inline`` calls would wait for ever."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "selfdev.lock", "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        (folder / "lock").unlink(missing_ok=True)
        yield True


def _ninja_dir() -> str:
    """The folder of the pip package's ``ninja`` (a dependency), else none ("")."""
    try:
        import ninja
    except ImportError:
        return ""
    return str(ninja.BIN_DIR)


def build_dir() -> Path:
    """Where the kernel is built: ``$XDG_CACHE_HOME/selfdev_torch/extensions`` (``~/.cache/...``),
    one folder per torch install (a build holds its headers' paths and is valid only for that
    torch), Python, machine and :data:`SOURCE` (a changed kernel builds anew: its ``.so`` is
    imported without ``ninja``'s check); the flags are portable, so any CPU of the architecture
    runs it."""
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    install = hashlib.sha1(str(Path(torch.__file__).parent).encode()).hexdigest()[:8]
    source = hashlib.sha1(SOURCE.encode()).hexdigest()[:8]
    name = f"nearest-{torch.__version__}-py{sys.version_info.major}{sys.version_info.minor}"
    return home / "selfdev_torch" / "extensions" / f"{name}-{platform.machine()}-{install}-{source}"
