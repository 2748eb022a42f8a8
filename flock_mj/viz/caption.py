"""Text burnt into video frames with numpy: the episode's step, outcome counts and policy name.

Glyphs of printable ASCII are rasterised once per font size by matplotlib (DejaVu Sans Mono,
which ships with it) into an atlas of equal cells; a caption is then one gather of its glyphs
and one blend into the frame, ~0.1 ms for two lines at 480 px (MuJoCo's own overlay text,
`mjr_overlay`, needs the Renderer's private GL context).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

from flock_mj.errors import ConfigError

FIRST_CHAR, LAST_CHAR = 32, 126
"""The atlas holds printable ASCII; any other character is drawn as "?"."""
FONT = "DejaVu Sans Mono"
BACKDROP = 0.45
"""The box behind a caption keeps this fraction of the frame's brightness."""
MIN_FONT_PX, MAX_FONT_PX = 6, 200


@functools.lru_cache(maxsize=8)
def glyph_atlas(font_px: int) -> np.ndarray:
    """(95, cell height, cell width) float32 coverage in [0, 1] of chr(32) .. chr(126).

    Args:
        font_px: the font size in pixels (the em height), MIN_FONT_PX .. MAX_FONT_PX.
    """
    if not MIN_FONT_PX <= font_px <= MAX_FONT_PX:
        raise ConfigError(f"font_px = {font_px} outside {MIN_FONT_PX}..{MAX_FONT_PX}")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = LAST_CHAR - FIRST_CHAR + 1
    cell_w, cell_h = math.ceil(0.62 * font_px), math.ceil(1.25 * font_px)
    dpi = 100.0
    fig = Figure(figsize=(n * cell_w / dpi, cell_h / dpi), dpi=dpi)
    fig.patch.set_alpha(0.0)
    canvas = FigureCanvasAgg(fig)
    points = font_px * 72.0 / dpi
    baseline = 0.26 * font_px / cell_h  # DejaVu's descent is 0.24 em
    for i in range(n):
        fig.text(i / n, baseline, chr(FIRST_CHAR + i), fontsize=points, family=FONT,
                 color="white", va="baseline", ha="left")
    canvas.draw()
    alpha = np.asarray(canvas.buffer_rgba())[..., 3].astype(np.float32) / 255.0
    return np.ascontiguousarray(alpha.reshape(cell_h, n, cell_w).transpose(1, 0, 2))


def text_mask(line: str, font_px: int) -> np.ndarray:
    """(cell height, len(line) * cell width) float32 coverage of one line of text."""
    atlas = glyph_atlas(font_px)
    codes = np.frombuffer(line.encode("ascii", "replace"), np.uint8).astype(np.int64)
    index = np.where((codes >= FIRST_CHAR) & (codes <= LAST_CHAR), codes - FIRST_CHAR,
                     ord("?") - FIRST_CHAR)
    glyphs = atlas[index]  # (n, h, w)
    return glyphs.transpose(1, 0, 2).reshape(atlas.shape[1], -1)


def draw_caption(image: np.ndarray, lines: Sequence[str], font_px: int | None = None,
                 corner: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Draws white `lines` on a darkened box into the top-left of `image`, in place.

    Args:
        image: (H, W, 3) uint8 frame.
        lines: text lines, top to bottom (printable ASCII).
        font_px: font size in pixels; None: H / 30, at least 10.
        corner: (row, col) of the box's top-left pixel.

    Returns:
        `image`, drawn into; text beyond its right or bottom edge is cut off.
    """
    if not lines:
        return image
    h, w = image.shape[:2]
    px = font_px if font_px is not None else max(10, round(h / 30))
    masks = [text_mask(line, px) for line in lines]
    pad = max(2, px // 3)
    box_h = sum(m.shape[0] for m in masks) + 2 * pad
    box_w = max(m.shape[1] for m in masks) + 2 * pad
    r0, c0 = corner
    r1, c1 = min(h, r0 + box_h), min(w, c0 + box_w)
    if r1 <= r0 or c1 <= c0:
        return image
    coverage = np.zeros((box_h, box_w), np.float32)
    row = pad
    for m in masks:
        coverage[row:row + m.shape[0], pad:pad + m.shape[1]] = m
        row += m.shape[0]
    coverage = coverage[:r1 - r0, :c1 - c0, None]
    region = image[r0:r1, c0:c1].astype(np.float32) * BACKDROP
    region += (255.0 - region) * coverage
    image[r0:r1, c0:c1] = region.astype(np.uint8)
    return image
