"""Writes the test panorama of ``conf/env/light_scene_image.yaml``: ``conf/env/scenes/office.png``.

    python scripts/make_panorama.py                 # regenerate the shipped file
    python scripts/make_panorama.py --out my.png --step 1

The image is the patch scene of ``conf/env/light_scene.yaml`` (its light patches, background
texture and ``scene_seed``) seen as a photograph: rendered without noise over pan [-120, 120]
and tilt [-110, 70] (all the camera can see from the ERS-210's head limits; the ranges
``light_scene_image.yaml`` declares), ``--step`` degrees per pixel, scaled so that its
brightest pixel is 255, and saved as an 8-bit grayscale PNG. ``tests/test_light_scene.py``
checks that the shipped file is what this script writes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import hydra
import numpy as np
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "conf" / "env" / "light_scene.yaml"
OUT = ROOT / "conf" / "env" / "scenes" / "office.png"
PAN, TILT = (-120.0, 120.0), (-110.0, 70.0)


def panorama(step: float = 2.0) -> np.ndarray:
    """The panorama of ``light_scene.yaml`` as 8-bit grey levels ``(H, W)``, top row first."""
    env = hydra.utils.instantiate(OmegaConf.load(SCENE))
    image = env.panorama(PAN, TILT, step).numpy()
    return np.round(255.0 * image / image.max()).astype(np.uint8)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=OUT, help=f"PNG to write (default {OUT.relative_to(ROOT)})"
    )
    parser.add_argument("--step", type=float, default=2.0, help="degrees per pixel (default 2)")
    args = parser.parse_args()
    from PIL import Image  # Pillow: a dependency of matplotlib

    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(panorama(args.step)).save(args.out, optimize=True)
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
