"""The fast path: one fused step for the configurations it supports (the ``compile`` key).

:func:`unsupported` checks a built run against a whitelist of the parts and config keys the
fast step implements; anything else (a predictor, option or environment added later) runs on the
eager reference path, with one line saying why. See :mod:`selfdev_torch.fast.prototype`.
"""

from selfdev_torch.fast.support import COMPILE_VALUES, cache_dir, compile_mode, unsupported

cache_dir()  # the compile cache's default location, before torch picks its own

__all__ = ["COMPILE_VALUES", "cache_dir", "compile_mode", "unsupported"]
