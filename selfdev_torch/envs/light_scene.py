"""The scene of the paper's robot experiment (section 4): an AIBO head in front of light patches.

A static world of light seen through a camera of limited field of view. The world is either

- a set of **light patches**, Gaussian blobs in angle, on a dim, smooth, low-contrast
  **background** texture (so the brightest point is always defined and the scene is "an
  uncontrolled office setting" rather than black); or
- a grayscale **panorama image** (e.g. a photograph) whose x and y axes map to pan and tilt.

World angles are degrees. Pan grows to the right, tilt grows upwards; a pixel sees the world at
``true head + its offset from the image centre`` (a linear, distortion-free camera). Perception
is the paper's ``S = (i_dpan, i_dtilt, h_pan, h_tilt)``: the offset of the brightest pixel from
the image centre and the *measured* head position; commands are executed with noise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from selfdev_torch import checks
from selfdev_torch.config import CONF  # relative image paths are also looked up there
from selfdev_torch.envs.base import Environment
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import ConfigError, Tensor

# The AIBO ERS-210 (Sony's published specifications): camera field of view and head joint ranges.
ERS210_FOV = (57.6, 47.8)  # horizontal, vertical, degrees
ERS210_PAN = (-89.6, 89.6)  # head pan, degrees
ERS210_TILT = (-82.0, 43.0)  # head tilt, degrees

TEXTURE_WAVES = 16  # plane waves summed into the background texture


class PatchScene:
    """Gaussian light patches on a smooth background; intensity at any world angle.

    ``I(p, t) = background · (1 + contrast · texture(p, t)) + Σ_k I_k exp(−d_k² / 2 w_k²)`` with
    ``d_k`` the angular distance to the patch centre and ``texture`` a sum of
    :data:`TEXTURE_WAVES` plane waves of random direction, phase and a wavelength between one and
    three ``scale`` (unit variance), drawn from ``seed`` alone. Every term is separable in pan
    and tilt, so a camera image is one batched matrix product (:meth:`grid`).
    """

    def __init__(
        self,
        centres: Tensor,
        intensities: Tensor,
        widths: Tensor,
        background: float,
        contrast: float,
        scale: float,
        seed: int,
    ) -> None:
        self.centres, self.intensities, self.widths = centres, intensities, widths  # (K, 2), (K,), (K,)
        self.background, self.contrast = background, contrast
        rng = AgentRNG(torch.tensor([seed]), name="light_scene/background")
        angle = rng.uniform((TEXTURE_WAVES,), 0.0, 2 * math.pi)[0]
        wavelength = scale * (1.0 + 2.0 * rng.uniform((TEXTURE_WAVES,))[0])
        self.phase = rng.uniform((TEXTURE_WAVES,), 0.0, 2 * math.pi)[0]
        k = 2 * math.pi / wavelength
        self.k_pan, self.k_tilt = k * torch.cos(angle), k * torch.sin(angle)  # (J,) rad / degree
        self.amplitude = math.sqrt(2.0 / TEXTURE_WAVES)  # each cosine has variance 1/2

    def to(self, device: torch.device) -> PatchScene:
        for name in ("centres", "intensities", "widths", "phase", "k_pan", "k_tilt"):
            setattr(self, name, getattr(self, name).to(device))
        return self

    def pan_terms(self, pan: Tensor) -> Tensor:
        """Pan factors ``gp (..., J')`` of the separable scene ``I = Σ_j gp_j(pan) · gt_j(tilt)``."""
        patch = torch.exp(-((pan[..., None] - self.centres[:, 0]) ** 2) / (2.0 * self.widths**2))
        wave = self.k_pan * pan[..., None]  # cos(a + b) = cos a cos b − sin a sin b
        level = torch.ones_like(pan)[..., None]
        return torch.cat([patch, torch.cos(wave), -torch.sin(wave), level], dim=-1)

    def tilt_terms(self, tilt: Tensor) -> Tensor:
        """Tilt factors ``gt (..., J')``: patch peaks, texture amplitudes and the mean level."""
        patch = self.intensities * torch.exp(
            -((tilt[..., None] - self.centres[:, 1]) ** 2) / (2.0 * self.widths**2)
        )
        wave = self.k_tilt * tilt[..., None] + self.phase
        scale = self.background * self.contrast * self.amplitude
        level = torch.full_like(tilt, self.background)[..., None]
        return torch.cat([patch, scale * torch.cos(wave), scale * torch.sin(wave), level], dim=-1)

    def intensity(self, pan: Tensor, tilt: Tensor) -> Tensor:
        """The scene at world angles ``pan``, ``tilt`` (same shape, degrees)."""
        return (self.pan_terms(pan) * self.tilt_terms(tilt)).sum(-1)

    def grid(self, pan: Tensor, tilt: Tensor) -> Tensor:
        """The image of pixel columns at ``pan (A, W)`` and rows at ``tilt (A, H)``: ``(A, H, W)``."""
        return torch.bmm(self.tilt_terms(tilt), self.pan_terms(pan).transpose(1, 2))

    def maxima(self) -> Tensor:
        """The patch centres ``(K, 2)``, world pan and tilt."""
        return self.centres.clone()


class ImageScene:
    """A grayscale panorama: image x spans ``pan`` (left to right), y spans ``tilt`` (top to
    bottom: ``tilt[1]`` at the top row's upper edge, ``tilt[0]`` at the bottom row's lower edge).

    Intensities are the pixel values over 255 (8-bit) or 65535 (16-bit), sampled bilinearly
    (``grid_sample``, ``align_corners=False``: the ranges are the outer edges of the border
    pixels); beyond the image the border pixels continue.
    """

    def __init__(self, path: Path, pan: tuple[float, float], tilt: tuple[float, float]) -> None:
        self.path, self.pan, self.tilt = path, pan, tilt
        self.pixels = torch.from_numpy(_read_grayscale(path))  # (Hi, Wi) in [0, 1]

    def to(self, device: torch.device) -> ImageScene:
        self.pixels = self.pixels.to(device)
        return self

    def intensity(self, pan: Tensor, tilt: Tensor) -> Tensor:
        """The image at world angles ``pan``, ``tilt`` (same shape, degrees)."""
        (p0, p1), (t0, t1) = self.pan, self.tilt
        x = 2.0 * (pan - p0) / (p1 - p0) - 1.0
        y = 2.0 * (t1 - tilt) / (t1 - t0) - 1.0
        where = torch.stack([x, y], dim=-1).reshape(1, -1, 1, 2)
        image = self.pixels.to(pan.dtype)[None, None]
        out = F.grid_sample(image, where, mode="bilinear", padding_mode="border", align_corners=False)
        return out.reshape(pan.shape)

    def grid(self, pan: Tensor, tilt: Tensor) -> Tensor:
        """The image of pixel columns at ``pan (A, W)`` and rows at ``tilt (A, H)``: ``(A, H, W)``."""
        pan, tilt = torch.broadcast_tensors(pan[:, None, :], tilt[:, :, None])
        return self.intensity(pan, tilt)

    def maxima(self, radius: float = 5.0, threshold: float | None = None) -> Tensor:
        """Local maxima of the image ``(K, 2)``, world pan and tilt, brightest first.

        A pixel is a maximum if no pixel within ``radius`` degrees is brighter and its value is at
        least ``threshold`` (default: a quarter of the way from the image's median to its
        maximum, which leaves out the bumps of a dim background). Of equal neighbours (a plateau)
        the first is kept.
        """
        image = self.pixels.cpu()
        height, width = image.shape
        (p0, p1), (t0, t1) = self.pan, self.tilt
        step_pan, step_tilt = (p1 - p0) / width, (t1 - t0) / height
        if threshold is None:
            median = float(image.median())
            threshold = median + 0.25 * (float(image.max()) - median)
        rx, ry = max(1, round(radius / step_pan)), max(1, round(radius / step_tilt))
        pooled = F.max_pool2d(image[None, None], (2 * ry + 1, 2 * rx + 1), stride=1, padding=(ry, rx))[0, 0]
        rows, cols = torch.nonzero((image >= pooled) & (image >= threshold), as_tuple=True)
        order = torch.argsort(image[rows, cols], descending=True, stable=True)
        kept: list[tuple[float, float]] = []
        for r, c in zip(rows[order].tolist(), cols[order].tolist(), strict=True):
            point = (p0 + (c + 0.5) * step_pan, t1 - (r + 0.5) * step_tilt)
            if all(math.dist(point, other) > radius for other in kept):
                kept.append(point)
        return torch.tensor(kept, dtype=torch.get_default_dtype()).reshape(-1, 2)


def _read_grayscale(path: Path) -> np.ndarray:
    from PIL import Image  # Pillow: a dependency of matplotlib

    try:
        with Image.open(path) as picture:
            picture.load()
            deep = picture.mode in ("I", "I;16", "I;16B", "I;16L")
            pixels = np.asarray(picture if deep else picture.convert("L"), dtype=np.float64)
    except OSError as error:
        raise ConfigError("image", f"cannot read {str(path)!r} as an image: {error}") from None
    pixels = pixels / (65535.0 if deep else 255.0)
    return pixels.astype(np.float32)


def resolve_image(value: Any) -> Path:
    """``image``: an existing file; a relative path is looked up from the working directory, then
    from ``conf/``."""
    if not isinstance(value, str | Path) or not str(value):
        raise ConfigError("image", f"must be the path of an image file, got {value!r}")
    path = Path(value).expanduser()
    for candidate in (path, CONF / path) if not path.is_absolute() else (path,):
        if candidate.is_file():
            return candidate
    raise ConfigError("image", f"no such file: {str(value)!r} (looked in the working directory and {CONF})")


class LightScene(Environment):
    """An AIBO ERS-210 head in a static scene of light (section 4), for ``A`` agents at once.

    One step: the command is clipped to ``motor_limits``, executed with noise
    (``actual = m · (1 + motor_noise_relative · n₁) + motor_noise · n₂``, ``n`` standard
    normal), and the head is clipped to its limits. The camera renders an ``(A, H, W)`` image,
    each pixel sampling the scene at ``true head + pixel offset`` (plus ``pixel_noise``); the
    brightest pixel gives ``(i_dpan, i_dtilt)``, its offset from the image centre (``> 0``:
    right of / above the centre, i.e. ``i = light − h`` as in the simulation). ``h`` is the
    measured head: true head plus ``N(0, sensor_noise²)``, drawn afresh each step. Every noise
    comes from the agent's own stream (a child of the ``rng`` given to :meth:`reset`, one child
    per noise), so agents are independent and runs reproducible; a noise of 0 draws nothing.

    Ground truth (``light_pan``, ``light_tilt``): the world position of the brightest pixel,
    true head + its offset.

    Args:
        positions: ``[[pan, tilt], ...]`` world centres of the light patches, degrees.
        intensities: peak intensity of each patch (added to the background).
        widths: Gaussian standard deviation of each patch, degrees.
        background: mean intensity of the background.
        background_contrast: standard deviation of the background texture, relative to its mean.
        background_scale: shortest wavelength of the texture, degrees (longest: three times it).
        scene_seed: seed of the texture; the same scene for every agent and every run seed.
        image: a grayscale panorama file instead of patches (with ``positions`` left empty).
        image_pan, image_tilt: ``[min, max]`` world pan of the image's left and right edges and
            tilt of its bottom and top edges, degrees.
        fov: ``[width, height]`` field of view of the camera, degrees.
        resolution: ``[width, height]`` of the camera image, pixels.
        pan_limits, tilt_limits: ``[min, max]`` head positions, degrees.
        motor_limits: ``[[min, max] pan, [min, max] tilt]`` of a relative command, degrees/step.
        initial_head: ``[pan, tilt]`` true head position at ``t = 0``.
        sensor_noise: standard deviation of the measured head position, degrees.
        motor_noise: standard deviation of the executed move, degrees per step.
        motor_noise_relative: standard deviation of the executed move, as a fraction of it.
        pixel_noise: standard deviation of each pixel's intensity noise (camera noise).
    """

    def __init__(
        self,
        positions: Sequence[Sequence[float]] | None = None,
        intensities: Sequence[float] | None = None,
        widths: Sequence[float] | None = None,
        background: float = 0.2,
        background_contrast: float = 0.2,
        background_scale: float = 20.0,
        scene_seed: int = 0,
        image: str | None = None,
        image_pan: Sequence[float] = (-180.0, 180.0),
        image_tilt: Sequence[float] = (-90.0, 90.0),
        fov: Sequence[float] = ERS210_FOV,
        resolution: Sequence[int] = (44, 36),
        pan_limits: Sequence[float] = ERS210_PAN,
        tilt_limits: Sequence[float] = ERS210_TILT,
        motor_limits: Sequence[Sequence[float]] = ((-3.0, 3.0), (-3.0, 3.0)),
        initial_head: Sequence[float] = (0.0, 0.0),
        sensor_noise: float = 0.5,
        motor_noise: float = 0.3,
        motor_noise_relative: float = 0.2,
        pixel_noise: float = 0.01,
    ) -> None:
        self.scene = _scene(
            positions,
            intensities,
            widths,
            image,
            image_pan,
            image_tilt,
            scene_seed,
            checks.number("background", background, 0.0),
            checks.number("background_contrast", background_contrast, 0.0),
            checks.number("background_scale", background_scale, 0.0, open_low=True),
        )
        fov_w, fov_h = (
            checks.number(f"fov[{i}]", v, 0.0, 180.0, open_low=True) for i, v in enumerate(_pair("fov", fov))
        )
        width, height = (
            checks.integer(f"resolution[{i}]", v, 1) for i, v in enumerate(_pair("resolution", resolution))
        )
        self.fov, self.resolution = (fov_w, fov_h), (width, height)
        self.pan_limits = checks.interval("pan_limits", pan_limits)
        self.tilt_limits = checks.interval("tilt_limits", tilt_limits)
        motor = [
            checks.interval(f"motor_limits[{i}]", r)
            for i, r in enumerate(_pair("motor_limits", motor_limits))
        ]
        self.initial_head = _initial_head(initial_head, self.pan_limits, self.tilt_limits)
        self.sensor_noise = checks.number("sensor_noise", sensor_noise, 0.0)
        self.motor_noise = checks.number("motor_noise", motor_noise, 0.0)
        self.motor_noise_relative = checks.number("motor_noise_relative", motor_noise_relative, 0.0)
        self.pixel_noise = checks.number("pixel_noise", pixel_noise, 0.0)
        # pixel centres' offsets from the image centre: columns left to right, rows top to bottom
        self.pan_offsets = (torch.arange(width) + 0.5 - width / 2) * (fov_w / width)  # (W,)
        self.tilt_offsets = (height / 2 - torch.arange(height) - 0.5) * (fov_h / height)  # (H,)
        (pmin, pmax), (tmin, tmax) = self.pan_limits, self.tilt_limits
        self.sensory_ranges = torch.tensor(
            [[-fov_w / 2, fov_w / 2], [-fov_h / 2, fov_h / 2], [pmin, pmax], [tmin, tmax]]
        )
        self.motor_ranges = torch.tensor(motor)
        self._head = self._light = torch.zeros(0, 2)
        self._rng: dict[str, AgentRNG] = {}

    # --- the scene -------------------------------------------------------------------------

    def maxima(self) -> Tensor:
        """The scene's true local light maxima ``(K, 2)``, world pan and tilt (for fig 13): the
        patch centres, or the local maxima found on the image (:meth:`ImageScene.maxima`)."""
        return self.scene.maxima()

    def panorama(
        self,
        pan: Sequence[float] = (-120.0, 120.0),
        tilt: Sequence[float] = (-110.0, 70.0),
        step: float = 1.0,
    ) -> Tensor:
        """The whole scene as an image ``(H, W)``: pixels of ``step`` degrees tiling ``pan``
        (left to right) and ``tilt`` (top row at ``tilt[1]``), sampled at their centres, without
        noise. The default ranges cover all the camera can see from the ERS-210's head limits."""
        (p0, p1), (t0, t1) = checks.interval("pan", pan), checks.interval("tilt", tilt)
        step = checks.number("step", step, 0.0, open_low=True)
        columns = p0 + step * (torch.arange(round((p1 - p0) / step)) + 0.5)
        rows = t1 - step * (torch.arange(round((t1 - t0) / step)) + 0.5)
        device = self.pan_offsets.device
        return self.scene.grid(columns[None].to(device), rows[None].to(device))[0]

    def render(self, head: Tensor | None = None) -> Tensor:
        """The camera images ``(A, H, W)`` from ``head (A, 2)`` (default: the true head), without
        pixel noise; row 0 is the top, column 0 the left."""
        head = self._head if head is None else head
        pan = head[:, 0:1] + self.pan_offsets.to(head.device)  # (A, W)
        tilt = head[:, 1:2] + self.tilt_offsets.to(head.device)  # (A, H)
        return self.scene.grid(pan, tilt)

    # --- the environment contract ------------------------------------------------------------

    def reset(self, agents: int, rng: AgentRNG, device: torch.device) -> Tensor:
        self.sensory_ranges = self.sensory_ranges.to(device)
        self.motor_ranges = self.motor_ranges.to(device)
        self.pan_offsets, self.tilt_offsets = self.pan_offsets.to(device), self.tilt_offsets.to(device)
        self.scene = self.scene.to(device)
        own = rng.child("light_scene")
        self._rng = {name: own.child(name) for name in ("motor", "sensor", "pixel")}
        self._low = torch.tensor([self.pan_limits[0], self.tilt_limits[0]], device=device)
        self._high = torch.tensor([self.pan_limits[1], self.tilt_limits[1]], device=device)
        self._head = torch.tensor(self.initial_head, device=device).expand(agents, 2).clone()
        return self.perceive()

    def perceive(self) -> Tensor:
        """``S = (i_dpan, i_dtilt, h_pan, h_tilt) (A, 4)`` of the current head; sets :meth:`light`."""
        image = self.render()  # (A, H, W)
        if self.pixel_noise > 0.0:
            image = image + self.pixel_noise * self._rng["pixel"].normal(image.shape[1:])
        brightest = image.flatten(1).argmax(-1)  # (A,) first of equal maxima
        row, col = brightest // image.shape[2], brightest % image.shape[2]
        offset = torch.stack([self.pan_offsets[col], self.tilt_offsets[row]], dim=-1)  # (A, 2)
        self._light = self._head + offset
        measured = self._head
        if self.sensor_noise > 0.0:
            measured = measured + self.sensor_noise * self._rng["sensor"].normal((2,))
        return torch.cat([offset, measured], dim=-1)

    def step(self, command: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        """Execute ``M(t) (A, 2)`` with noise, clip the head to its limits, perceive ``S(t+1)``."""
        move = torch.minimum(torch.maximum(command, self.motor_ranges[:, 0]), self.motor_ranges[:, 1])
        if self.motor_noise_relative > 0.0:
            move = move * (1.0 + self.motor_noise_relative * self._rng["motor"].normal((2,)))
        if self.motor_noise > 0.0:
            move = move + self.motor_noise * self._rng["motor"].normal((2,))
        self._head = torch.minimum(torch.maximum(self._head + move, self._low), self._high)
        sensory = self.perceive()
        return sensory, {"light_pan": self._light[:, 0], "light_tilt": self._light[:, 1]}

    def light(self) -> Tensor:
        """World ``(pan, tilt)`` of the brightest point perceived last, ``(A, 2)``."""
        return self._light.clone()

    def head(self) -> Tensor:
        """The true head position ``(A, 2)`` (the agent only sees it measured, with noise)."""
        return self._head.clone()

    def state_dict(self) -> dict[str, Tensor]:
        state = {"head": self._head.clone(), "light": self._light.clone()}
        state.update(
            {f"rng_{name}": torch.tensor(r.state_dict()["counter"]) for name, r in self._rng.items()}
        )
        return state

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        self._head, self._light = state["head"].clone(), state["light"].clone()
        for name, r in self._rng.items():
            r.load_state_dict({"counter": int(state[f"rng_{name}"])})


# --- argument checks ----------------------------------------------------------------------


def _pair(key: str, value: Any) -> Sequence[Any]:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
        raise ConfigError(key, f"must be a list of 2 values, got {value!r}")
    return value


def _initial_head(value: Any, pan: tuple[float, float], tilt: tuple[float, float]) -> tuple[float, float]:
    pan0, tilt0 = checks.numbers("initial_head", value, 2)
    for key, v, (low, high) in (("initial_head[0]", pan0, pan), ("initial_head[1]", tilt0, tilt)):
        if not low <= v <= high:
            raise ConfigError(key, f"must lie within the head limits [{low}, {high}], got {v}")
    return pan0, tilt0


def _scene(
    positions: Any,
    intensities: Any,
    widths: Any,
    image: Any,
    image_pan: Any,
    image_tilt: Any,
    seed: Any,
    background: float,
    contrast: float,
    scale: float,
) -> PatchScene | ImageScene:
    """The patch scene, or the image scene if ``image`` is set."""
    if image is not None:
        if positions:
            raise ConfigError("image", "give either an image or light patches (positions), not both")
        path = resolve_image(image)
        return ImageScene(
            path, checks.interval("image_pan", image_pan), checks.interval("image_tilt", image_tilt)
        )
    if not isinstance(positions, Sequence) or isinstance(positions, str) or not positions:
        raise ConfigError(
            "positions", f"must be a list of [pan, tilt] patch centres (or set image), got {positions!r}"
        )
    centres = [checks.numbers(f"positions[{k}]", p, 2) for k, p in enumerate(positions)]
    count = len(centres)
    peaks = checks.numbers("intensities", intensities, count, 0.0)
    sigmas = checks.numbers("widths", widths, count, 0.0)
    for k, w in enumerate(sigmas):
        if w <= 0.0:
            raise ConfigError(f"widths[{k}]", f"must be a number in (0, inf], got {w}")
    return PatchScene(
        torch.tensor(centres),
        torch.tensor(peaks),
        torch.tensor(sigmas),
        background,
        contrast,
        scale,
        checks.integer("scene_seed", seed, 0),
    )
