"""The colours every picture uses: p(target) in viridis, attention in inferno, the target box green
and the scored candidate blue (the paper's Fig. 5 convention), magenta for the regions a
suggested error category names."""

from __future__ import annotations

import cv2
import numpy as np

P_COLORMAP, ATTENTION_COLORMAP = "viridis", "inferno"
GREEN, BLUE = (40, 220, 60), (40, 110, 255)   # target, scored candidate
SUGGESTED = (235, 50, 190)   # a region a suggested error category names (in no colour map)


def colormap_lut(name: str) -> np.ndarray:
    """[256, 3] uint8 RGB lookup table of an OpenCV colour map (viridis, inferno, ...)."""
    code = getattr(cv2, f"COLORMAP_{name.upper()}")
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8).reshape(-1, 1), code)
    return lut[:, 0, ::-1].copy()


VIRIDIS = colormap_lut(P_COLORMAP)
INFERNO = colormap_lut(ATTENTION_COLORMAP)


def colours(values: np.ndarray, lut: np.ndarray = VIRIDIS) -> np.ndarray:
    """Values in [0, 1] -> [N, 3] uint8 RGB."""
    idx = np.clip(np.round(np.asarray(values, dtype=np.float64) * 255), 0, 255).astype(int)
    return lut[idx]
