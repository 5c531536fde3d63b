"""The report's deviation maps and histogram, drawn straight into images (Pillow, DejaVu fonts).

The maps are images already (the scan rasterised by :func:`.figures.splat`); around them go titles,
labelled leaders, a colour bar with the band marked, and for the histogram its bars, axes and
ticks. Drawn with matplotlib the three took ~1 s at 10 M points, plus ~0.55 s to import pyplot;
drawn here ~0.55 s (a third of it PNG compression). 110 pixels to the inch, as the report always was.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

from scanqc.app.report.figures import VIEWS, color_table, splat, view_points
from scanqc.app.report.pdfdoc import mpl_data

DPI = 110


@cache
def font(points: float, bold: bool = False):
    """DejaVu Sans (matplotlib's own copy: always installed with ScanQC) at ``points`` for ``DPI``."""
    from PIL import ImageFont

    folder = mpl_data() / "fonts" / "ttf"
    return ImageFont.truetype(
        str(folder / ("DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf")), round(points * DPI / 72)
    )


def png(img, level: int = 3) -> bytes:
    """An RGB image as PNG, its rows unfiltered: these maps are runs of flat colour, which zlib packs
    smaller unfiltered (315 KB for the four views) than after Pillow's adaptive row filters (460 KB),
    and ~4x sooner (0.03 s, not 0.1 s)."""
    import struct
    import zlib

    a = np.asarray(img.convert("RGB"), dtype=np.uint8)
    h, w = a.shape[:2]
    rows = np.concatenate([np.zeros((h, 1), np.uint8), a.reshape(h, 3 * w)], axis=1)  # filter byte 0: none

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(rows.tobytes(), level))
        + chunk(b"IEND", b"")
    )


def nice_ticks(lo: float, hi: float, target: int = 7) -> list[float]:
    """Round values (1, 2, 2.5 or 5 x 10^k apart) in [lo, hi], about ``target`` of them."""
    if not hi > lo:
        return [lo]
    raw = (hi - lo) / target
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(s * mag for s in (1, 2, 2.5, 5, 10) if s * mag >= raw * 0.999)
    first = math.ceil(lo / step - 1e-9)
    return [k * step for k in range(first, int(math.floor(hi / step + 1e-9)) + 1)]


def tick_text(v: float, ticks: list[float]) -> str:
    step = abs(ticks[1] - ticks[0]) if len(ticks) > 1 else abs(v) or 1.0
    dec = max(
        0,
        -math.floor(math.log10(step) + 1e-9)
        + (1 if round(step / 10.0 ** math.floor(math.log10(step)), 3) == 2.5 else 0),
    )
    s = f"{v:.{dec}f}"
    return "0" if float(s) == 0 else s


def _vertical_text(img, x: int, yc: int, text: str, size: float) -> None:
    """``text`` turned 90 degrees (read bottom to top), its left edge at x, centred on yc."""
    from PIL import Image, ImageDraw

    f = font(size)
    l, t, r, b = f.getbbox(text)
    strip = Image.new("RGB", (r - l + 2, b - t + 2), "white")
    ImageDraw.Draw(strip).text((1 - l, 1 - t), text, font=f, fill="black")
    strip = strip.rotate(90, expand=True)
    img.paste(strip, (x, yc - strip.height // 2))


def colorbar(img, box: tuple[int, int, int, int], tol, rng, unit: str, legend: str | None = None) -> None:
    """The vertical colour bar in ``box`` (left, top, right, bottom): the colour map over the colour
    range, the band's limits as black lines, ticks and the label on its right (``legend``: what the
    values and the band are, instead of "deviation" and "band")."""
    from PIL import Image, ImageDraw

    L, T, R, B = box
    lo, hi, lut, _ = color_table(tol, rng)
    v = hi - (np.arange(B - T) + 0.5) / (B - T) * (hi - lo)  # top row: hi
    idx = np.clip((np.clip((v - lo) / (hi - lo), 0, 1) * len(lut)).astype(np.int64), 0, len(lut) - 1)
    img.paste(Image.fromarray(np.repeat(lut[idx][:, None, :], R - L, axis=1)), (L, T))
    d = ImageDraw.Draw(img)
    at = lambda x: int(round(B - (x - lo) / (hi - lo) * (B - T)))  # noqa: E731
    for t in (tol.lower, tol.upper):
        if lo < t < hi:
            d.line([(L, at(t)), (R, at(t))], fill="black", width=2)
    d.rectangle([L, T, R, B], outline="black")
    ticks = nice_ticks(lo, hi)
    f = font(7)
    for t in ticks:
        d.line([(R, at(t)), (R + 4, at(t))], fill="black")
        d.text((R + 6, at(t)), tick_text(t, ticks), font=f, fill="black", anchor="lm")
    width = max(int(f.getlength(tick_text(t, ticks))) for t in ticks)
    u = f" {unit}" if unit else ""
    what, bounds = legend or "deviation", "band" if legend is None else ""
    label = (
        f"{what}{' (' + unit + ')' if unit else ''}: {bounds + ' ' if bounds else ''}[{tol.lower:g}, {tol.upper:g}]{u}"
        f" green; darker beyond [{lo:g}, {hi:g}]"
    )
    _vertical_text(img, R + 12 + width, (T + B) // 2, label, 9)


def _labels(d, labels, project) -> None:
    """Each (text, point) as a boxed label beside the point with a leader to it: up and right first, else the
    first other place (up left, down right, down left, then further out) where it covers no label already
    drawn, so a callout never hides a region's or a characteristic's flag."""
    f = font(7, bold=True)
    off = round(6 * DPI / 72)
    placed: list[tuple[int, int, int, int]] = []
    for text, point in labels:
        x, y = project(np.asarray(point, float))
        if x is None:
            continue
        box = None
        for k in range(1, 9):
            for sx, sy in ((1, -1), (-1, -1), (1, 1), (-1, 1)):
                anchor = ("l" if sx > 0 else "r") + ("b" if sy < 0 else "t")
                at = (x + sx * k * off, y + sy * k * off)
                l, t, r, b = d.textbbox(at, text, font=f, anchor=anchor)
                cand = (l - 2, t - 2, r + 2, b + 2)
                if not any(cand[0] < q[2] and q[0] < cand[2] and cand[1] < q[3] and q[1] < cand[3] for q in placed):
                    box = (cand, at, anchor)
                    break
            if box is not None:
                break
        if box is None:  # crowded everywhere: the first place
            at, anchor = (x + off, y - off), "lb"
            l, t, r, b = d.textbbox(at, text, font=f, anchor=anchor)
            box = ((l - 2, t - 2, r + 2, b + 2), at, anchor)
        (l, t, r, b), at, anchor = box
        corner = (l if anchor[0] == "l" else r, b if anchor[1] == "b" else t)
        d.line([(x, y), corner], fill=(51, 51, 51), width=1)
        d.rectangle([l, t, r, b], fill="white", outline=(77, 77, 77))
        d.text(at, text, font=f, fill="black", anchor=anchor)
        placed.append((l, t, r, b))


def views_png(
    points,
    dev,
    tol,
    *,
    cad_points=None,
    rng: float | None = None,
    max_points: int = 200_000,
    seed: int = 0,
    labels=(),
    unit: str = "",
    only: str | None = None,
    spacing: float | None = None,
    legend: str | None = None,
) -> bytes:
    """The four fixed orthographic views (or the one ``only`` names, large) of the scan coloured by
    deviation, the CAD in light grey behind (see :func:`.figures.view_points`), the ``labels`` on
    every view and the colour bar: a 1100 x 902 PNG."""
    from PIL import Image, ImageDraw

    P, rgb, size = view_points(points, dev, tol, rng=rng, max_points=max_points, seed=seed, spacing=spacing)
    W, H = 1100, 902
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    views = [v for v in VIEWS if only is None or v[0] == only]
    left, right, top, bottom, gap = int(0.01 * W), int(0.88 * W), int(0.04 * H), int(0.99 * H), 8
    cols = 1 if only else 2
    cw, ch = (right - left - gap * (cols - 1)) // cols, (bottom - top - gap * (cols - 1)) // cols
    C = None if cad_points is None else np.asarray(cad_points)
    title_h = round(16 * DPI / 72)
    for k, (title, view, up) in enumerate(views):
        x0, y0 = left + (k % cols) * (cw + gap), top + (k // cols) * (ch + gap)
        d.text((x0 + cw // 2, y0), title, font=font(10), fill="black", anchor="mt")
        _view(img, d, (x0, y0 + title_h, x0 + cw, y0 + ch), P, rgb, C, view, up, size, labels)
    colorbar(img, (int(0.9 * W), int(0.15 * H), int(0.92 * W), int(0.85 * H)), tol, rng, unit, legend)
    return png(img)


def _view(img, d, box, P, rgb, C, view, up, size, labels) -> None:
    """One view drawn into ``box`` (left, top, right, bottom), centred, its aspect kept."""
    from PIL import Image

    v = np.asarray(view, float)
    v /= np.linalg.norm(v)
    x_axis = np.cross(np.asarray(up, float), v)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(v, x_axis)
    layers = [] if C is None else [(C @ x_axis, C @ y_axis, C @ v, np.full((len(C), 3), 0.88), 0.0)]
    layers.append((P @ x_axis, P @ y_axis, P @ v, np.asarray(rgb, float)[:, :3], size))
    L, T, R, B = box
    pic, (u0, u1, v0, v1) = splat(layers, (R - L, B - T))
    h, w = pic.shape[:2]
    ox, oy = L + (R - L - w) // 2, T + (B - T - h) // 2
    img.paste(Image.fromarray(np.round(pic * 255).astype(np.uint8)), (ox, oy))

    def project(q):
        x, y = ox + (q @ x_axis - u0) / (u1 - u0) * w, oy + (v1 - q @ y_axis) / (v1 - v0) * h
        return (x, y) if L <= x <= R and T <= y <= B else (None, None)

    _labels(d, labels, project)


def histogram_png(dev, tol, *, rng: float | None = None, unit: str = "", stats=None) -> bytes:
    """The deviation histogram (:func:`.figures.histogram_bins`: the bins the UI draws) with the
    band's limits dashed and the mean marked: a 1100 x 396 PNG. ``stats``: the deviations'
    DeviationStats when known (their extremes and mean are not computed again)."""
    from PIL import Image, ImageDraw

    from scanqc.app.report.figures import histogram_bins

    d = np.asarray(dev)
    centers, counts, colors, width = histogram_bins(
        d, tol, rng, extremes=None if stats is None else (stats.min, stats.max)
    )
    W, H = 1100, 396
    img = Image.new("RGB", (W, H), "white")
    g = ImageDraw.Draw(img)
    L, R, T, B = int(0.085 * W), int(0.985 * W), int(0.07 * H), int(0.85 * H)
    a, b = centers[0] - width / 2, centers[-1] + width / 2
    top = max(float(counts.max()) * 1.05, 1.0)
    X = lambda x: L + (x - a) / (b - a) * (R - L)  # noqa: E731
    Y = lambda y: B - y / top * (B - T)  # noqa: E731
    for c, n, rgb in zip(centers, counts, colors):
        if n:
            g.rectangle([X(c - width / 2), Y(n), X(c + width / 2), B], fill=tuple(int(round(255 * k)) for k in rgb))
    f8, f10 = font(8), font(10)
    for t, name in ((tol.lower, "lower"), (tol.upper, "upper")):
        if a < t < b:
            for y in range(T, B, 8):
                g.line([(X(t), y), (X(t), min(y + 4, B))], fill="black", width=2)
            g.text((X(t) + 3, T + 0.05 * (B - T)), f"{name} {t:g}", font=f8, fill="black", anchor="lt")
    mean = float(np.mean(d)) if stats is None else stats.mean
    if a < mean < b:
        g.line([(X(mean), T), (X(mean), B)], fill=(68, 68, 68), width=1)
    g.rectangle([L, T, R, B], outline="black")
    xt = [t for t in nice_ticks(a, b, 9) if a <= t <= b]
    for t in xt:
        g.line([(X(t), B), (X(t), B + 4)], fill="black")
        g.text((X(t), B + 6), tick_text(t, xt), font=f10, fill="black", anchor="mt")
    yt = nice_ticks(0.0, top, 7)
    for t in yt:
        g.line([(L - 4, Y(t)), (L, Y(t))], fill="black")
        g.text((L - 6, Y(t)), f"{t:.0f}", font=f10, fill="black", anchor="rm")
    g.text(
        ((L + R) // 2, H - 4),
        f"deviation ({unit or 'CAD units'}; positive = excess material)",
        font=f10,
        fill="black",
        anchor="mb",
    )
    _vertical_text(img, 4, (T + B) // 2, "points", 10)
    return png(img)
