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
torch's threads (``at::parallel_for``); it is built on first use, once per torch install,
Python and machine, into ``$XDG_CACHE_HOME/selfdev_torch/extensions`` (``~/.cache/...``). Where
it cannot be built (no compiler) one warning says so and ``torch.topk`` serves; CUDA tensors
always take ``topk``.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import sys
import warnings
from pathlib import Path
from types import ModuleType

import torch

from selfdev_torch.types import Tensor

MOST = 8  # the kernel's largest k (its k + 1 smallest live in registers); beyond, topk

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
    kernel = _kernel() if _native(squared, k) else None
    if kernel is None:
        return tuple(torch.topk(squared.clamp_min_(0.0).sqrt_(), k, dim=-1, largest=False))  # type: ignore[return-value]
    values, index, _ = kernel.nearest(squared, k)
    return values, index


def _native(squared: Tensor, k: int) -> bool:
    """Whether the kernel takes these distances: on CPU, float or double, contiguous, k ≤ MOST."""
    laid_out = squared.dim() > 0 and squared.is_contiguous() and 1 <= k <= min(MOST, squared.shape[-1])
    return squared.device.type == "cpu" and squared.dtype in (torch.float32, torch.float64) and laid_out


@functools.cache
def _kernel() -> ModuleType | None:
    """The built kernel, or None (with one warning) where it cannot be built."""
    try:
        from torch.utils.cpp_extension import load_inline

        folder = build_dir()
        folder.mkdir(parents=True, exist_ok=True)
        path = os.environ.get("PATH", "")
        try:  # torch runs `ninja` from PATH: the venv's (pip's ninja) first, found unactivated too
            os.environ["PATH"] = os.pathsep.join(filter(None, [_ninja_dir(), path]))
            return load_inline(
                "selfdev_nearest",
                SOURCE,
                functions=["nearest"],
                extra_cflags=["-O3", "-fopenmp"],  # OpenMP: at::parallel_for is inlined here
                extra_ldflags=["-fopenmp"],
                build_directory=str(folder),
                verbose=False,
            )
        finally:
            os.environ["PATH"] = path
    except Exception as error:  # no compiler, no ninja, a failed build: topk serves
        why = (str(error).strip().splitlines() or [type(error).__name__])[0]
        warnings.warn(f"the native prototype search did not build ({why}); using torch.topk", stacklevel=3)
        return None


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
    torch), Python and machine; the flags are portable, so any CPU of the architecture runs it."""
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    install = hashlib.sha1(str(Path(torch.__file__).parent).encode()).hexdigest()[:8]
    name = f"nearest-{torch.__version__}-py{sys.version_info.major}{sys.version_info.minor}"
    return home / "selfdev_torch" / "extensions" / f"{name}-{platform.machine()}-{install}"
