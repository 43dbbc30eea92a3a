"""Environments: the world the head looks at (docs/architecture.md, "Parts and contracts")."""

from selfdev_torch.envs.base import Environment
from selfdev_torch.envs.light_scene import LightScene
from selfdev_torch.envs.noisy_tv import NoisyTV
from selfdev_torch.envs.sinusoidal_light import SinusoidalLight

__all__ = ["Environment", "LightScene", "NoisyTV", "SinusoidalLight"]
