"""RGB pictures of a site: a shaded top-down height field beside a side section with the bucket."""

from __future__ import annotations

import numpy as np

SAND_LOW = np.array([120, 92, 58], dtype=np.float64)
SAND_HIGH = np.array([236, 206, 150], dtype=np.float64)


def shaded_height(h: np.ndarray, max_height: float) -> np.ndarray:
    """(nx, ny) heights [m] -> (ny, nx, 3) uint8: sand colours by height with hill shading."""
    p = np.pad(h, 1, mode="edge")  # 3 x 3 box blur: grain-scale speckle off, relief kept
    h = sum(p[i : i + h.shape[0], j : j + h.shape[1]] for i in range(3) for j in range(3)) / 9.0
    t = np.clip(h / max(max_height, 1e-9), 0.0, 1.0)[..., None]
    rgb = SAND_LOW + (SAND_HIGH - SAND_LOW) * t
    gx, gy = np.gradient(h)
    shade = np.clip(1.0 - 3.0 * (gx + gy) / max(max_height, 1e-9) * h.shape[0] / 20.0, 0.6, 1.3)[..., None]
    return np.clip(rgb * shade, 0, 255).astype(np.uint8).transpose(1, 0, 2)


def render_site(sim, layout, heights: np.ndarray, info: dict, size: tuple[int, int] = (256, 512)) -> np.ndarray:
    """A (H, W, 3) uint8 picture: top view (left) and side section x-z (right) with bars.

    Args:
        sim: the simulator (LR particles and bucket are drawn).
        layout: the site layout.
        heights: (nx, ny) height field [m] of the whole site.
        info: the env's info dict (masses, target) for the load and dump bars.
        size: (height, width) of the picture in pixels.
    """
    from PIL import Image, ImageDraw

    hgt, wid = size
    half = wid // 2
    top = Image.fromarray(shaded_height(heights, layout.max_height)).resize((half, hgt), Image.BILINEAR)
    canvas = Image.new("RGB", (wid, hgt), (200, 220, 235))
    canvas.paste(top.transpose(Image.FLIP_TOP_BOTTOM), (0, 0))
    draw = ImageDraw.Draw(canvas)
    x_end, y_end = layout.domain_hi[0], layout.width

    def top_px(x, y):
        return x / x_end * half, hgt - y / y_end * hgt

    zx, zy = layout.zone_x, layout.zone_y
    draw.rectangle([top_px(zx[0], zy[1]), top_px(zx[1], zy[0])], outline=(30, 120, 30), width=2)
    b = sim.bucket
    bx, by = b.position[0], b.position[1]
    draw.rectangle([top_px(bx - 0.02, by + b.width / 2), top_px(bx + b.length, by - b.width / 2)],
                   outline=(60, 60, 70), width=2)  # fmt: skip

    # side section: LR particles in x-z, bucket outline, divider and zone
    z_top = layout.max_height * 1.6

    def side_px(x, z):
        return half + x / x_end * half, hgt - 20 - z / z_top * (hgt - 40)

    # LR particles as discs of their radius, darker farther back (larger y)
    x = sim.lr.x
    scale_px = half / x_end
    arr = np.asarray(canvas).copy()
    order = np.argsort(-x[:, 1], kind="stable")  # far ones first, near ones painted over them
    px = (half + x[order, 0] * scale_px).astype(int)
    pz = (hgt - 20 - x[order, 2] / z_top * (hgt - 40)).astype(int)
    depth = x[order, 1] / y_end
    colour = (np.array([196, 150, 90]) * (1.0 - 0.45 * depth[:, None])).astype(np.uint8)
    k = max(1, int(round(float(sim.lr.radius.mean()) * scale_px)))
    for di in range(-k, k + 1):
        for dj in range(-k, k + 1):
            if di * di + dj * dj > k * k:
                continue
            ix = np.clip(px + di, half, wid - 1)
            iz = np.clip(pz + dj, 0, hgt - 1)
            arr[iz, ix] = colour
    canvas = Image.fromarray(arr)
    draw = ImageDraw.Draw(canvas)
    d0, d1 = layout.divider_x
    draw.rectangle([side_px(d0, layout.divider_height), side_px(d1, 0.0)], fill=(90, 90, 100))
    draw.line([side_px(zx[0], 0.0), side_px(zx[1], 0.0)], fill=(30, 120, 30), width=3)
    draw.line([side_px(0.0, 0.0), side_px(x_end, 0.0)], fill=(60, 60, 60), width=1)
    outline = np.array([[b.length, 0, b.height], [0, 0, b.height], [0, 0, 0], [b.length, 0, 0]])
    world = outline @ b.rotation.T + b.position
    draw.line([side_px(p[0], p[2]) for p in world], fill=(40, 40, 50), width=3)
    target = max(info.get("target_mass", 1.0), 1e-9)
    for k, (key, colour) in enumerate((("mass_in_bucket", (200, 120, 40)), ("mass_dumped", (30, 140, 30)))):
        frac = min(info.get(key, 0.0) / target, 1.0)
        y0 = 6 + 10 * k
        draw.rectangle([half + 6, y0, wid - 6, y0 + 6], outline=(80, 80, 80))
        draw.rectangle([half + 6, y0, half + 6 + frac * (half - 12), y0 + 6], fill=colour)
    return np.asarray(canvas, dtype=np.uint8)
