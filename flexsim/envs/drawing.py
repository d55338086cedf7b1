"""A 2-D drawing of the arm for ``render_mode="rgb_array"`` where MuJoCo has no OpenGL backend:
the links as the MuJoCo model bends them (blue), the rigid arm at the reference (grey), numpy only."""

from __future__ import annotations

import numpy as np

__all__ = ["draw_arm"]

SIZE_PX = 480


def _paint(img, pts, color, radius):
    """Thick polyline through ``pts`` (pixel coordinates)."""
    h, w, _ = img.shape
    yy, xx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    disk = (xx**2 + yy**2) <= radius**2
    for a, b in zip(pts[:-1], pts[1:]):
        n = int(np.ceil(np.hypot(*(b - a)))) + 1
        for p in np.linspace(a, b, n):
            x, y = int(round(p[0])), int(round(p[1]))
            y0, y1, x0, x1 = y - radius, y + radius + 1, x - radius, x + radius + 1
            if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
                continue
            img[y0:y1, x0:x1][disk] = color


def draw_arm(episode):
    """An (H, W, 3) uint8 image of the episode's arm now."""
    ep = episode
    d = ep.data
    n = ep.arm.segments
    xy = np.array([[d.site(f"link{k}_s{i}").xpos[:2] for i in range(n + 2)] for k in (1, 2)]).reshape(-1, 2)
    L1, L2 = ep.L1, ep.L2
    reach = 1.1 * (L1 + L2)
    to_px = lambda p: np.column_stack([SIZE_PX / 2 + p[:, 0] / reach * SIZE_PX / 2,  # noqa: E731
                                       SIZE_PX / 2 - p[:, 1] / reach * SIZE_PX / 2])
    img = np.full((SIZE_PX, SIZE_PX, 3), 255, np.uint8)
    k = min(ep.k, ep.nsamples - 1)
    r = ep.reference[k]
    elbow = L1 * np.array([np.cos(r[0]), np.sin(r[0])])
    rigid = np.array([[0.0, 0.0], elbow, elbow + L2 * np.array([np.cos(r[0] + r[1]), np.sin(r[0] + r[1])])])
    _paint(img, to_px(rigid), (200, 200, 200), 5)
    _paint(img, to_px(xy), (31, 119, 180), 2)
    _paint(img, to_px(np.zeros((1, 2))).repeat(2, 0), (0, 0, 0), 6)
    return img
