"""A PDF written directly: text in the standard Helvetica and Courier fonts, filled boxes, lines
and RGB images, on A4 pages (no plotting library: the report's four pages took matplotlib ~0.8 s,
this ~0.1 s).

The standard fonts need no embedding, and every PDF reader has them; they cover printable ASCII
here, and a text beyond it raises :class:`NotAscii` (the report then lays its pages out again with
matplotlib, whose embedded DejaVu fonts cover far more). Text widths come from the fonts' Adobe
metrics (the AFM files matplotlib ships), for centring and boxes. Coordinates are fractions of the
page, from its lower left corner, as matplotlib's figure coordinates.
"""

from __future__ import annotations

import io
import zlib
from functools import cache
from pathlib import Path

A4_PT = (595.28, 841.89)  # 8.27 x 11.69 in
FONTS = {
    ("sans", False): ("F1", "Helvetica", "phvr8a.afm"),
    ("sans", True): ("F2", "Helvetica-Bold", "phvb8a.afm"),
    ("mono", False): ("F3", "Courier", "pcrr8a.afm"),
    ("mono", True): ("F3", "Courier", "pcrr8a.afm"),
}
ASCENT, LINE = 0.72, 1.2  # Helvetica's cap-height-ish ascent and matplotlib's line spacing, in ems


class NotAscii(ValueError):
    """A text holds a character the standard fonts' encoding does not have here."""


def mpl_data() -> Path:
    """matplotlib's data folder (its fonts and metrics: always installed with ScanQC), found without importing it."""
    from importlib.util import find_spec

    return Path(find_spec("matplotlib").submodule_search_locations[0]) / "mpl-data"


@cache
def widths(afm: str) -> dict[int, int]:
    """Character code (printable ASCII) -> advance width in 1/1000 em, from the font's AFM file."""
    by_name, by_code = {}, {}
    text = (mpl_data() / "fonts" / "afm" / afm).read_text(encoding="latin-1")
    for line in text.splitlines():
        if line.startswith("C "):
            fields = dict(f.strip().split(" ", 1) for f in line.split(";") if f.strip().count(" ") >= 1)
            code, wx, name = int(fields["C"]), int(float(fields["WX"])), fields.get("N", "")
            by_name[name] = wx
            if 32 <= code <= 126:
                by_code[code] = wx
    by_code[39] = by_name.get(
        "quotesingle", by_code.get(39, 278)
    )  # WinAnsi's ' and ` (AFM codes are StandardEncoding's)
    by_code[96] = by_name.get("grave", by_code.get(96, 333))
    return by_code


def text_width(s: str, size: float, *, bold: bool = False, mono: bool = False) -> float:
    """Width of ``s`` at ``size`` points, in points."""
    w = widths(FONTS[("mono" if mono else "sans", bold)][2])
    return sum(w.get(ord(c), 556) for c in s) * size / 1000.0


def _escaped(s: str) -> bytes:
    if any(not (32 <= ord(c) <= 126) for c in s):
        raise NotAscii(s)
    return s.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)").encode("ascii")


def _rgb(color) -> str:
    return " ".join(f"{float(c):.4g}" for c in color[:3])


class Page:
    """One page's content (see the module docstring for coordinates)."""

    def __init__(self, doc: Document) -> None:
        self.doc, self.ops, self.images = doc, [], []
        self.W, self.H = A4_PT

    def text(
        self,
        x: float,
        y: float,
        s: str,
        size: float,
        *,
        bold=False,
        mono=False,
        color=(0, 0, 0),
        va="baseline",
        ha="left",
    ) -> None:
        """``s`` (lines split at newlines) at (x, y): ``va`` "baseline" (of the first line) or "top";
        ``ha`` "left", "center" or "right"."""
        font = FONTS[("mono" if mono else "sans", bold)][0]
        base = y * self.H - (ASCENT * size if va == "top" else 0.0)
        for i, line in enumerate(s.split("\n")):
            dx = text_width(line, size, bold=bold, mono=mono) * {"center": 0.5, "right": 1.0}.get(ha, 0.0)
            self.ops.append(
                b"BT /%s %.3f Tf %s rg %.2f %.2f Td (%s) Tj ET"
                % (font.encode(), size, _rgb(color).encode(), x * self.W - dx, base - i * LINE * size, _escaped(line))
            )

    def label(self, x: float, y: float, s: str, size: float, *, color, fill, pad: float) -> None:
        """Bold text in a filled box ``pad`` points wider on every side, its baseline at y."""
        s = f" {s} "
        w = text_width(s, size, bold=True)
        X, Y = x * self.W, y * self.H
        self.ops.append(
            b"%s rg %.2f %.2f %.2f %.2f re f"
            % (_rgb(fill).encode(), X - pad, Y - 0.21 * size - pad, w + 2 * pad, 0.93 * size + 2 * pad)
        )
        self.text(x, y, s, size, bold=True, color=color)

    def rect(self, x0, y0, x1, y1, *, fill=None, edge=None, lw: float = 0.5) -> None:
        r = b"%.2f %.2f %.2f %.2f re" % (x0 * self.W, y0 * self.H, (x1 - x0) * self.W, (y1 - y0) * self.H)
        if fill is not None:
            self.ops.append(b"%s rg %s f" % (_rgb(fill).encode(), r))
        if edge is not None:
            self.ops.append(b"%s RG %.2f w %s S" % (_rgb(edge).encode(), lw, r))

    def image(self, rect, png: bytes) -> None:
        """The PNG's pixels as large as fits ``rect`` ([left, bottom, width, height]), centred, its aspect kept."""
        direct = png_rgb_stream(png)
        if direct is not None:  # an 8-bit RGB PNG's compressed rows go in as they are (PDF reads PNG's row filters)
            w, h, data = direct
            name = self.doc.add_image(data, w, h, png_rows=True)
        else:
            from PIL import Image

            im = Image.open(io.BytesIO(png))
            bg = Image.new("RGB", im.size, (255, 255, 255))
            bg.paste(im, mask=im.convert("RGBA").getchannel("A"))
            w, h = bg.size
            name = self.doc.add_image(zlib.compress(bg.tobytes(), 6), w, h)
        L, B, RW, RH = rect[0] * self.W, rect[1] * self.H, rect[2] * self.W, rect[3] * self.H
        k = min(RW / w, RH / h)
        self.images.append(name)
        self.ops.append(
            b"q %.3f 0 0 %.3f %.2f %.2f cm /%s Do Q"
            % (w * k, h * k, L + (RW - w * k) / 2, B + (RH - h * k) / 2, name.encode())
        )


def png_rgb_stream(png: bytes):
    """(width, height, the concatenated IDAT data) of a non-interlaced 8-bit RGB PNG, else None."""
    import struct

    if png[:8] != b"\x89PNG\r\n\x1a\n":
        return None
    pos, idat, head = 8, [], None
    while pos + 8 <= len(png):
        n, kind = struct.unpack(">I4s", png[pos : pos + 8])
        body = png[pos + 8 : pos + 8 + n]
        if kind == b"IHDR":
            head = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
        pos += 12 + n
    if head is None or head[2:] != (8, 2, 0, 0, 0) or not idat:  # depth 8, colour type RGB, no interlace
        return None
    return head[0], head[1], b"".join(idat)


class Document:
    """Pages, then :meth:`write` (one pass: every object's offset recorded for the cross-reference table)."""

    def __init__(self) -> None:
        self.pages: list[Page] = []
        self._images: list[tuple[str, bytes, int, int]] = []

    def page(self) -> Page:
        p = Page(self)
        self.pages.append(p)
        return p

    def add_image(self, data: bytes, w: int, h: int, *, png_rows: bool = False) -> str:
        """An RGB image, ``data`` zlib-compressed: its rows as they are, or (``png_rows``) PNG's filtered rows."""
        name = f"Im{len(self._images) + 1}"
        self._images.append((name, data, w, h, png_rows))
        return name

    def write(self, path, *, title: str = "", creator: str = "") -> None:
        objs: list[bytes] = []

        def add(body: bytes) -> int:
            objs.append(body)
            return len(objs)

        fonts = {
            fid: add(b"<< /Type /Font /Subtype /Type1 /BaseFont /%s /Encoding /WinAnsiEncoding >>" % base.encode())
            for fid, base, _ in FONTS.values()
        }
        parms = b"/DecodeParms << /Predictor 15 /Colors 3 /BitsPerComponent 8 /Columns %d >> "
        images = {
            name: add(
                b"<< /Type /XObject /Subtype /Image /Width %d /Height %d /ColorSpace /DeviceRGB "
                b"/BitsPerComponent 8 /Filter /FlateDecode %s/Length %d >>\nstream\n%s\nendstream"
                % (w, h, parms % w if rows else b"", len(data), data)
            )
            for name, data, w, h, rows in self._images
        }
        font_res = b" ".join(b"/%s %d 0 R" % (f.encode(), n) for f, n in fonts.items())
        pages_id = add(b"")  # the page tree: its body once its pages are known
        kids = []
        for p in self.pages:
            content = zlib.compress(b"\n".join(p.ops), 6)
            c = add(b"<< /Length %d /Filter /FlateDecode >>\nstream\n%s\nendstream" % (len(content), content))
            xo = b" ".join(b"/%s %d 0 R" % (n.encode(), images[n]) for n in p.images)
            kids.append(
                add(
                    b"<< /Type /Page /Parent %d 0 R /MediaBox [0 0 %.2f %.2f] /Contents %d 0 R "
                    b"/Resources << /Font << %s >> /XObject << %s >> >> >>" % (pages_id, *A4_PT, c, font_res, xo)
                )
            )
        objs[pages_id - 1] = b"<< /Type /Pages /Kids [%s] /Count %d >>" % (
            b" ".join(b"%d 0 R" % k for k in kids),
            len(kids),
        )
        catalog = add(b"<< /Type /Catalog /Pages %d 0 R >>" % pages_id)
        info = add(b"<< /Title (%s) /Creator (%s) /Producer (ScanQC) >>" % (_escaped(title), _escaped(creator)))
        out = io.BytesIO()
        out.write(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
        offsets = []
        for i, body in enumerate(objs, 1):
            offsets.append(out.tell())
            out.write(b"%d 0 obj\n%s\nendobj\n" % (i, body))
        xref = out.tell()
        out.write(b"xref\n0 %d\n0000000000 65535 f \n" % (len(objs) + 1))
        out.write(b"".join(b"%010d 00000 n \n" % o for o in offsets))
        out.write(
            b"trailer\n<< /Size %d /Root %d 0 R /Info %d 0 R >>\nstartxref\n%d\n%%%%EOF\n"
            % (len(objs) + 1, catalog, info, xref)
        )
        Path(path).write_bytes(out.getvalue())
