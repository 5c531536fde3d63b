"""The report's PDF pages drawn with matplotlib: the same page calls as :mod:`.pdfdoc`, for text the
standard fonts cannot spell (matplotlib embeds DejaVu, which covers most scripts)."""

from __future__ import annotations

import io

A4 = (8.27, 11.69)  # inches


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class Page:
    def __init__(self) -> None:
        self.fig = _plt().figure(figsize=A4)

    def text(self, x, y, s, size, *, bold=False, mono=False, color=(0, 0, 0), va="baseline", ha="left") -> None:
        self.fig.text(
            x,
            y,
            s,
            fontsize=size,
            weight="bold" if bold else "normal",
            family="monospace" if mono else None,
            color=color,
            va=va,
            ha=ha,
        )

    def label(self, x, y, s, size, *, color, fill, pad) -> None:
        self.fig.text(
            x,
            y,
            f" {s} ",
            fontsize=size,
            weight="bold",
            color=color,
            bbox={"facecolor": fill, "edgecolor": "none", "pad": pad},
        )

    def rect(self, x0, y0, x1, y1, *, fill=None, edge=None, lw: float = 0.5) -> None:
        from matplotlib.patches import Rectangle

        self.fig.add_artist(
            Rectangle(
                (x0, y0),
                x1 - x0,
                y1 - y0,
                transform=self.fig.transFigure,
                lw=lw if edge is not None else 0,
                facecolor=fill if fill is not None else "none",
                edgecolor=edge if edge is not None else "none",
            )
        )

    def image(self, rect, png: bytes) -> None:
        import matplotlib.image as mpimg

        ax = self.fig.add_axes(rect)
        ax.imshow(mpimg.imread(io.BytesIO(png), format="png"))
        ax.axis("off")


class Document:
    def __init__(self) -> None:
        self.pages: list[Page] = []

    def page(self) -> Page:
        p = Page()
        self.pages.append(p)
        return p

    def write(self, path, *, title: str = "", creator: str = "") -> None:
        from matplotlib.backends.backend_pdf import PdfPages

        plt = _plt()
        with PdfPages(path, metadata={"Title": title, "Creator": creator}) as pdf:
            for p in self.pages:
                pdf.savefig(p.fig)
                plt.close(p.fig)
