"""Per-agent random streams that never depend on each other (docs/architecture.md, "The population rule").

Agent ``i`` of a run with ``seed=s`` draws from a stream keyed by ``s + i`` alone. The streams
are counter-based: draw number ``c`` of element ``j`` is a hash of ``(key, stream, c, j)``, so
all agents draw in one vectorised call, a population run equals the same agents run alone, and
the numbers are the same on every device. Each component takes its own named child stream, so
adding a draw in one part never shifts the numbers of another.
"""

from __future__ import annotations

import math
import zlib
from typing import Protocol

import torch

from selfdev_torch.types import Tensor


class Uniform(Protocol):
    """A source of :meth:`AgentRNG.uniform` draws (an :class:`AgentRNG`, or one drawing ahead)."""

    def uniform(self, shape: tuple[int, ...], low: float = 0.0, high: float = 1.0) -> Tensor: ...


_MASK32 = 0xFFFFFFFF


def _mul32(x: Tensor, constant: int) -> Tensor:
    """``(x * constant) mod 2**32`` for ``x`` in ``[0, 2**32)`` without int64 overflow."""
    low, high = constant & 0xFFFF, constant >> 16
    return (x * low + (((x * high) & 0xFFFF) << 16)) & _MASK32


def _mix32(x: Tensor) -> Tensor:
    """A 32-bit integer hash with good avalanche (Wellons' ``lowbias32``)."""
    x = x ^ (x >> 16)
    x = _mul32(x, 0x7FEB352D)
    x = x ^ (x >> 15)
    x = _mul32(x, 0x846CA68B)
    return x ^ (x >> 16)


def draw_bits(key: Tensor, salt: Tensor | int, count: int) -> Tensor:
    """The ``count`` 32-bit integers ``(A, count)`` of one draw of the streams ``key (A,)``,
    ``salt`` the hash of the draw's counter (:func:`_mix32_int`): element ``j`` depends on
    ``(key, counter, j)`` alone. Pure tensor ops, so a compiled graph draws the same bits."""
    index = torch.arange(count, device=key.device, dtype=torch.int64)
    draw = _mix32(key ^ salt)
    return _mix32(_mix32(draw[:, None] ^ index[None, :]) ^ key[:, None])


def _mix32_int(x: int) -> int:
    """:func:`_mix32` of a Python int (no tensor, so no host-to-device copy per draw)."""
    x &= _MASK32
    x ^= x >> 16
    x = (x * 0x7FEB352D) & _MASK32
    x ^= x >> 15
    x = (x * 0x846CA68B) & _MASK32
    return x ^ (x >> 16)


def to_uniform(bits: Tensor, low: float = 0.0, high: float = 1.0) -> Tensor:
    """32-bit integers → uniform floats in ``[low, high)`` (their top 24 bits)."""
    unit = (bits >> 8).to(torch.get_default_dtype()) * (1.0 / (1 << 24))
    return low + (high - low) * unit


class AgentRNG:
    """Independent random streams for ``A`` agents, keyed by their seeds ``seeds (A,)``."""

    def __init__(self, seeds: Tensor, name: str = "root", device: torch.device | str = "cpu"):
        self.device = torch.device(device)
        seeds = torch.as_tensor(seeds, dtype=torch.int64).to(self.device)
        salt = zlib.crc32(name.encode())
        self._key = _mix32(_mix32(seeds & _MASK32) ^ salt) ^ _mix32((seeds >> 32) & _MASK32)
        self.name = name
        self._counter = 0

    @classmethod
    def for_population(cls, seed: int, agents: int, device: torch.device | str = "cpu"):
        """Agent ``i`` gets seed ``seed + i``."""
        return cls(torch.arange(agents, dtype=torch.int64) + seed, device=device)

    @property
    def agents(self) -> int:
        return self._key.shape[0]

    def child(self, name: str) -> AgentRNG:
        """A stream of its own for a named component (same agents, unrelated numbers)."""
        out = AgentRNG.__new__(AgentRNG)
        out.device, out.name, out._counter = self.device, f"{self.name}/{name}", 0
        out._key = _mix32(self._key ^ zlib.crc32(name.encode()))
        return out

    def bits(self, shape: tuple[int, ...]) -> Tensor:
        """Uniform 32-bit integers ``(A, *shape)`` as int64; advances the stream by one draw."""
        out = draw_bits(self._key, _mix32_int(self._counter), math.prod(shape))
        self._counter += 1
        return out.reshape(self.agents, *shape)

    def uniform(self, shape: tuple[int, ...], low: float = 0.0, high: float = 1.0) -> Tensor:
        """Uniform floats in ``[low, high)``, shape ``(A, *shape)``, 24 bits of resolution.

        (``high`` itself can come out through float rounding when ``|low| >> high - low``.)
        """
        return to_uniform(self.bits(shape), low, high)

    def bits_ahead(self, count: int, draws: int) -> Tensor:
        """What :meth:`bits` ``((count,))`` gives at each of the next ``draws`` draws, in one
        call: ``(A, draws, count)``; the stream does not advance."""
        index = torch.arange(count, device=self.device, dtype=torch.int64)
        ahead = [_mix32_int(self._counter + d) for d in range(draws)]
        draw = _mix32(self._key[:, None] ^ torch.tensor(ahead, device=self.device))  # (A, draws)
        return _mix32(_mix32(draw[:, :, None] ^ index) ^ self._key[:, None, None])

    def normal(self, shape: tuple[int, ...]) -> Tensor:
        """Standard normal floats ``(A, *shape)`` (Box–Muller)."""
        u1 = self.uniform(shape).clamp_min(1.0 / (1 << 24))
        u2 = self.uniform(shape)
        return torch.sqrt(-2.0 * torch.log(u1)) * torch.cos(2.0 * math.pi * u2)

    def state_dict(self) -> dict:
        return {"counter": self._counter}

    def load_state_dict(self, state: dict) -> None:
        self._counter = int(state["counter"])
