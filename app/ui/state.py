"""One browser tab's state, with no viser in it: the loaded items, the undo history, the current
inspection and its callouts, the picked point pairs. Tested in plain pytest; the workspace shows it.

Metrology precision: an item's coordinates stay float64 in its own file frame; ``T`` maps them into
the workspace world, and the display shifts the world by one origin per workspace (float32 in the
browser around that origin)."""

from __future__ import annotations

import re
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# points sent to the browser per item (computations use all; the level of detail fills in closer views).
# 100,000: a software-rendered page (headless Chromium here) spent ~0.4 s a frame on 200,000 and viser draws
# a frame a second even when idle, which took 70 % of a core from the server during an inspection
DISPLAY_POINTS = 100_000
SCAN_COLORS = [
    (66, 135, 245),
    (245, 158, 66),
    (92, 184, 92),
    (217, 83, 79),
    (153, 102, 204),
    (91, 192, 222),
    (240, 173, 78),
    (128, 128, 128),
]
CAD_COLOR = (190, 190, 196)
MESH_COLOR = (86, 140, 200)  # a fused mesh: shaded blue, not the CAD's pale grey
HISTORY = 50  # undo steps kept


def safe_filename(name: str) -> str:
    """A file name that cannot choose a path: the base name's letters, digits, dot, dash, underscore."""
    base = Path(str(name).replace("\\", "/")).name
    base = re.sub(r"[^A-Za-z0-9._-]+", "_", base).lstrip(".") or "upload"
    return base[:120]


def spacing_hint(points: np.ndarray) -> float:
    from scanqc.registration.cloud.preprocess import measure_spacing

    try:
        return float(measure_spacing(points, sample=2000))
    except Exception:
        return float(np.linalg.norm(np.ptp(points, axis=0))) / 500.0


@dataclass(eq=False)
class Item:
    """A loaded scan or mesh. ``T`` maps its file coordinates into the workspace world."""

    id: str
    name: str
    kind: str  # "scan" | "cad" | "mesh" (a fused result)
    cloud: object | None  # scanqc.registration.PointCloud
    mesh: object | None  # scanqc.registration.Mesh
    path: str
    origin: np.ndarray  # local origin of the item's own coordinates
    T: np.ndarray = field(default_factory=lambda: np.eye(4))
    color: tuple = (128, 128, 128)
    point_size: float = 1.0
    visible: bool = True
    stitch: bool = False  # "Include in stitch" (scans only): each scan is ticked on purpose, never by default
    units: str = "auto"  # the units last chosen for this item (the Inspect panel shows them again)
    display_idx: np.ndarray | None = None
    heat: np.ndarray | None = None  # per displayed point RGB (uint8) when showing deviations
    shade: np.ndarray | None = None  # per displayed point light factor of the plain colour (the scene fills it)

    @property
    def points(self) -> np.ndarray:
        """Full-resolution points in the item's file frame (mesh: its vertices)."""
        return self.cloud.points if self.cloud is not None else self.mesh.vertices

    def world_points(self) -> np.ndarray:
        from scanqc.registration.transforms import apply

        return apply(self.T, self.points)


def _note(number: int, on: str) -> str:
    return f"callout {number}" + (f" {on}" if on else "")


@dataclass(frozen=True)
class Callout:
    """A labelled deviation at one scan point (CAD frame), as it goes into the report."""

    point: tuple[float, float, float]
    deviation: float
    note: str
    index: int
    on: str = ""  # the feature the point belongs to, in words (a STEP part)
    number: int = 0  # its number, kept when another callout is removed

    def to_report(self) -> dict:
        return {"point": list(self.point), "deviation": self.deviation, "note": self.note, "number": self.number}


class WorkspaceState:
    """Items, history, inspection, callouts and picked pairs of one tab. Not thread-safe by itself:
    the workspace holds its lock around every change."""

    def __init__(self, display_points: int = DISPLAY_POINTS) -> None:
        self.display_points = int(display_points)  # a scan over this many points is drawn as a seeded subset
        self.items: dict[str, Item] = {}
        self.history: list[list[tuple[str, np.ndarray]]] = []
        self.world_origin: np.ndarray | None = None
        self.inspection = None  # scanqc.registration.inspection.pipeline.InspectionResult
        self.inspection_items: tuple[str, str] | None = None  # (scan id, cad id)
        self.callouts: list[Callout] = []
        self.pairs: list[tuple[np.ndarray, np.ndarray | None]] = []

    # ---------------------------------------------------------------- items
    def add(self, geom, *, name: str, path: str = "", kind: str | None = None, T=None) -> Item:
        from scanqc.registration import Mesh
        from scanqc.registration.cloud.preprocess import local_origin

        is_mesh = isinstance(geom, Mesh)
        pts = geom.vertices if is_mesh else geom.points
        origin = local_origin(pts)
        if self.world_origin is None:
            self.world_origin = origin.copy()
        n_scans = sum(1 for it in self.items.values() if it.kind == "scan")
        item = Item(
            id=uuid.uuid4().hex[:8],
            name=self.unique(name),
            kind=kind or ("cad" if is_mesh else "scan"),
            cloud=None if is_mesh else geom,
            mesh=geom if is_mesh else None,
            path=path,
            origin=origin,
            T=np.eye(4) if T is None else np.asarray(T, dtype=np.float64),
            color=(MESH_COLOR if kind == "mesh" else CAD_COLOR) if is_mesh else SCAN_COLORS[n_scans % len(SCAN_COLORS)],
        )
        if not is_mesh:
            n = len(geom.points)
            k = self.display_points
            item.display_idx = np.arange(n) if n <= k else np.sort(np.random.default_rng(0).choice(n, k, replace=False))
            item.point_size = float(f"{spacing_hint(geom.points) * 1.5:.2g}")  # two significant digits on the slider
        self.items[item.id] = item
        return item

    def unique(self, name: str) -> str:
        names = {it.name for it in self.items.values()}
        if name not in names:
            return name
        k = 2
        while f"{name} ({k})" in names:
            k += 1
        return f"{name} ({k})"

    def by_name(self, name: str) -> Item:
        from scanqc.registration import ParameterError

        for it in self.items.values():
            if it.name == name:
                return it
        raise ParameterError(f"no loaded item named {name!r}")

    def names(self, kind: str | None = None) -> list[str]:
        """Item names; ``kind="cloud"`` for scans (point clouds), ``"mesh"`` for CAD and fused meshes."""
        if kind == "cloud":
            return [it.name for it in self.items.values() if it.cloud is not None]
        if kind == "mesh":
            return [it.name for it in self.items.values() if it.mesh is not None]
        return [it.name for it in self.items.values()]

    def remove(self, item_id: str) -> Item | None:
        """Forget an item, its history entries and an inspection that used it."""
        item = self.items.pop(item_id, None)
        if item is None:
            return None
        self.history = [s for s in ([c for c in step if c[0] != item_id] for step in self.history) if s]
        if self.inspection_items and item_id in self.inspection_items:
            self.clear_inspection()
        return item

    def display_T(self, item: Item) -> np.ndarray:
        """Item file frame -> display frame (the world shifted by the workspace origin)."""
        from scanqc.registration.transforms import translation

        return translation(-self.world_origin) @ item.T @ translation(item.origin)

    # ---------------------------------------------------------------- poses and undo
    def move(self, item: Item, T, *, record: bool = True) -> None:
        """Set an item's pose; ``record`` keeps the previous one for :meth:`undo`."""
        if record:
            self.push([(item.id, item.T)])
        item.T = np.asarray(T, dtype=np.float64)

    def push(self, changes: list[tuple[str, np.ndarray]]) -> None:
        self.history.append([(i, np.array(T, dtype=np.float64)) for i, T in changes])
        del self.history[:-HISTORY]

    def undo(self) -> list[Item]:
        """Walk back one step; returns the items moved (empty when there is nothing to undo)."""
        if not self.history:
            return []
        moved = []
        for item_id, T in self.history.pop():
            if item_id in self.items:
                self.items[item_id].T = T
                moved.append(self.items[item_id])
        return moved

    # ---------------------------------------------------------------- inspection
    def set_inspection(self, result, scan: Item, cad: Item) -> None:
        self.clear_inspection()
        self.inspection, self.inspection_items = result, (scan.id, cad.id)

    def clear_inspection(self) -> None:
        if self.inspection_items and self.inspection_items[0] in self.items:
            self.items[self.inspection_items[0]].heat = None
        self.inspection, self.inspection_items, self.callouts = None, None, []

    def inspected(self) -> tuple[Item, Item]:
        from scanqc.registration import ParameterError

        if self.inspection is None:
            raise ParameterError("run an inspection first")
        return self.items[self.inspection_items[0]], self.items[self.inspection_items[1]]

    def rejudge(self, tolerance, pass_pct: float, excursion=(None, None), rule: str | None = None) -> None:
        """The current inspection judged against another band, pass share, excursion limit ((k, size)) or decision
        rule, with no re-run."""
        from scanqc.registration.inspection.pipeline import rejudge

        if self.inspection is not None:
            limit = excursion if excursion[0] is not None else None
            self.inspection = rejudge(
                self.inspection, tolerance, pass_pct=pass_pct, excursion_limit=limit, decision_rule=rule
            )

    def clear_callouts(self) -> None:
        self.callouts = []

    def remove_callout(self, number: int) -> Callout:
        """Remove callout #number; the others keep their numbers (a report or a note that names #3 still means
        the same point)."""
        from scanqc.registration import ParameterError

        at = next((i for i, c in enumerate(self.callouts) if c.number == number), None)
        if at is None:
            have = ", ".join(f"#{c.number}" for c in self.callouts) or "none"
            raise ParameterError(f"there is no callout #{number} (placed: {have})")
        return self.callouts.pop(at)

    def add_callout(self, index: int) -> Callout:
        r = self.inspection
        from scanqc.app.ui.gdt_view import feature_at

        on = feature_at(r, int(index))
        number = max((c.number for c in self.callouts), default=0) + 1
        c = Callout(
            point=tuple(float(v) for v in r.points_cad[index]),
            deviation=float(r.deviations[index]),
            note=_note(number, on),
            index=int(index),
            on=on,
            number=number,
        )
        self.callouts.append(c)
        return c

    # ---------------------------------------------------------------- picked pairs
    def wants_moving_pick(self) -> bool:
        """Whether the next pick is on the Moving item (else on Fixed, to complete the pair)."""
        return not self.pairs or self.pairs[-1][1] is not None

    def add_pick(self, p: np.ndarray) -> None:
        if self.wants_moving_pick():
            self.pairs.append((np.asarray(p, dtype=np.float64), None))
        else:
            self.pairs[-1] = (self.pairs[-1][0], np.asarray(p, dtype=np.float64))

    def complete_pairs(self) -> list[tuple[np.ndarray, np.ndarray]]:
        return [(a, b) for a, b in self.pairs if b is not None]
