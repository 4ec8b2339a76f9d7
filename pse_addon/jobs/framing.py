"""Camera framing of the turntable (numpy only): how far the camera must be, per frame, so that
the part spans a given share of the image width and stays inside the image."""

from __future__ import annotations

import numpy as np


def camera_basis(angle, elevation):
    """Camera position direction (unit, from the pivot), right and up vectors for a turntable angle (rad)."""
    c, s = np.cos(angle), np.sin(angle)
    pos = np.array([s * np.cos(elevation), -c * np.cos(elevation), np.sin(elevation)])   # Rz(angle) (0, -cos e, sin e)
    forward = -pos
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return pos, right, up


def projected_box(points, distance, angle, elevation, lens_mm=50.0, sensor_mm=36.0, aspect=4 / 3):
    """(x_min, x_max, y_min, y_max) of the points in image coordinates: x in widths, y in heights,
    0 at the centre, for a camera ``distance`` from the pivot (points relative to the pivot)."""
    pos, right, up = camera_basis(angle, elevation)
    rel = points - distance * pos
    depth = rel @ -pos
    if depth.min() <= 1e-9:
        return -np.inf, np.inf, -np.inf, np.inf      # the camera is inside the part
    x = (lens_mm / sensor_mm) * (rel @ right) / depth
    y = (lens_mm / sensor_mm) * (rel @ up) / depth * aspect
    return float(x.min()), float(x.max()), float(y.min()), float(y.max())


def frame_views(points, angles, elevation, lens_mm=50.0, sensor_mm=36.0, aspect=4 / 3, width_share=0.66,
                fill=0.92, bands=(0.0, 0.0)):
    """Per angle: the camera distance at which the part spans ``width_share`` of the image width
    (moved back where it would not fit in ``fill`` of the width or of the height left between the
    legend ``bands``), and the lens shift (x, y, in image widths, as Blender's camera shift) that
    centres it there.

    Parameters
    ----------
    bands : (top, right)
        Bands kept free for the legend along the top and the right edge of the image, in image widths.

    Returns (distances (n,), shifts (n, 2))."""
    top, right = bands[0] * aspect, bands[1]            # in image heights, in image widths
    free = max(1.0 - top, 0.2)
    free_x = max(1.0 - right, 0.2)
    centre_x, centre_y = -0.5 * right, -0.5 * top
    P = np.asarray(points, dtype=float)
    size = float(np.linalg.norm(np.ptp(P, axis=0))) or 1.0
    dists, shifts = [], []
    for a in angles:
        d = 2.0 * size
        for _ in range(60):
            x0, x1, y0, y1 = projected_box(P, d, a, elevation, lens_mm, sensor_mm, aspect)
            scale = max((x1 - x0) / width_share, (x1 - x0) / (fill * free_x), (y1 - y0) / (fill * free))
            if not np.isfinite(scale):
                d *= 2.0
                continue
            if abs(scale - 1.0) < 1e-4:
                break
            d *= scale
        x0, x1, y0, y1 = projected_box(P, d, a, elevation, lens_mm, sensor_mm, aspect)
        dists.append(d)
        shifts.append((0.5 * (x0 + x1) - centre_x, (0.5 * (y0 + y1) - centre_y) / aspect))
    return np.array(dists), np.array(shifts)
