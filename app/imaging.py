"""Depth image to PNG for the dashboard."""

from __future__ import annotations

import io

import numpy as np

FULL_SCALE_M = 0.002


def depth_png(depth: np.ndarray) -> bytes:
    """(H, W) gel indentation in metres -> grey PNG bytes (2 mm = white), upscaled 4x."""
    from PIL import Image

    grey = (np.clip(np.asarray(depth, float) / FULL_SCALE_M, 0, 1) * 255).astype(np.uint8)
    img = Image.fromarray(grey).resize((grey.shape[1] * 4, grey.shape[0] * 4), Image.NEAREST)
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()
