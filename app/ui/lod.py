"""Level of detail for scans bigger than the browser is sent: the whole scan shows at once as a seeded
subset (``state.DISPLAY_POINTS``), and where the camera looks closer the scan's own points fill in.

After the camera rests (a short debounce), each visible scan whose subset leaves points out gets a
second point cloud under its node: its full-resolution points inside the view cone, up to
``DETAIL_POINTS`` (a seeded subset of them when there are more), in the same colours as its subset
(the heatmap where it is inspected). Seen whole (the cone holds most of the scan), the subset is
what shows and the detail goes. Computations never use the display points: this is drawing only."""

from __future__ import annotations

import logging
import threading

import numpy as np

log = logging.getLogger(__name__)

DETAIL_POINTS = 300_000
REST_S = 0.35  # the camera has rested this long: refine
WHOLE = 0.6  # the cone holds more than this share of the scan: it is seen whole, the subset is enough


def in_view(P: np.ndarray, eye: np.ndarray, forward: np.ndarray, tan_half: float) -> np.ndarray:
    """Mask of the points inside the view cone (apex ``eye``, unit axis ``forward``, half-angle's tangent)."""
    V = P - eye
    t = V @ forward
    perp2 = np.einsum("ij,ij->i", V, V) - t * t
    return (t > 0) & (perp2 <= (t * tan_half) ** 2)


def detail_indices(
    P: np.ndarray, shown: int, eye, forward, tan_half: float, cap: int = DETAIL_POINTS, seed: int = 0
) -> np.ndarray | None:
    """The indices of ``P`` to draw in detail for this view, or None when the subset of ``shown``
    points is enough (it is the whole scan, the scan is seen whole, or nothing of it is in view)."""
    if len(P) <= shown:
        return None
    eye, forward = np.asarray(eye, float), np.asarray(forward, float)
    lo, hi = P.min(axis=0), P.max(axis=0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    if in_view(corners, eye, forward, tan_half).all():
        return None  # the cone is convex: its box in view, the whole scan is (the common case, and no pass over P)
    mask = in_view(P, eye, forward, tan_half)
    n_in = int(np.count_nonzero(mask))
    if n_in == 0 or n_in > WHOLE * len(P):
        return None
    idx = np.flatnonzero(mask)
    if len(idx) > cap:
        idx = np.sort(np.random.default_rng(seed).choice(idx, cap, replace=False))
    return idx


def count_words(item, detail: int = 0) -> str:
    """The item panel's count: all its points, those drawn, and those the view added."""
    n, shown = len(item.points), item.display_idx
    words = f"{n:,} {'vertices' if item.mesh is not None else 'points'}"
    if shown is not None and len(shown) < n:
        words += f", {len(shown):,} shown" + (f" + {detail:,} in view" if detail else "")
    return words


class LevelOfDetail:
    """One workspace's level of detail: its drawn scans refined when the camera rests."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self._timer: threading.Timer | None = None
        self._timer_lock = threading.Lock()
        ws.client.camera.on_update(lambda _cam: self._camera_moved())

    def _camera_moved(self) -> None:
        with self._timer_lock:
            if self._timer is not None:
                self._timer.cancel()
            self._timer = threading.Timer(REST_S, self._refine_all)
            self._timer.daemon = True
            self._timer.start()

    def _camera_cone(self):
        cam = self.ws.client.camera
        eye, look = np.asarray(cam.position, float), np.asarray(cam.look_at, float)
        forward = look - eye
        if not np.linalg.norm(forward) > 0:
            return None
        aspect = float(getattr(cam, "aspect", 1.0) or 1.0)
        return eye, forward / np.linalg.norm(forward), float(np.tan(cam.fov / 2) * np.hypot(1.0, aspect))

    def _refine_all(self) -> None:
        try:
            cone = self._camera_cone()
            if cone is None:
                return
            ws = self.ws
            with ws.lock:
                items = [it for it in ws.state.items.values() if it.cloud is not None and it.id in ws.views]
            for item in items:
                self.refine(item, cone)
        except Exception:
            log.exception("level of detail failed")

    def refine(self, item, cone=None, *, again: bool = False) -> None:
        """Draw (or drop) ``item``'s detail for the current view (the same points are not sent twice,
        unless ``again``: new colours)."""
        from scanqc.app.ui import scene

        ws = self.ws
        cone = cone or self._camera_cone()
        view = ws.views.get(item.id)
        if view is None or cone is None:
            return
        idx = None
        if item.display_idx is not None and item.visible:
            eye, forward, tan_half = cone
            D_inv = np.linalg.inv(ws.state.display_T(item))  # display frame -> the item's drawn (local) frame
            eye_f = D_inv[:3, :3] @ eye + D_inv[:3, 3] + item.origin  # -> its file frame
            idx = detail_indices(item.points, len(item.display_idx), eye_f, D_inv[:3, :3] @ forward, tan_half)
        same = (
            idx is None
            and view.detail is None
            or (idx is not None and view.detail_idx is not None and np.array_equal(idx, view.detail_idx))
        )
        if same and not again:
            return
        colors = self.detail_colors(item, idx) if idx is not None else None
        with ws.lock:
            if item.id not in ws.views:  # removed meanwhile
                return
            scene.draw_detail(ws.client.scene, item, view, idx, colors)
            view.detail_idx = idx
            if view.count is not None:
                view.count.content = count_words(item, 0 if idx is None else len(idx))

    def detail_colors(self, item, idx: np.ndarray) -> np.ndarray:
        """The detail's colours: the inspected scan's heatmap, else the scan's shaded colour."""
        from scanqc.app.report.figures import deviation_colors_u8
        from scanqc.app.ui import scene

        r = self.ws.state.inspection
        if (
            item.heat is not None
            and r is not None
            and r.deviations is not None
            and len(r.deviations) == len(item.points)
        ):
            return deviation_colors_u8(r.deviations[idx], r.tolerance, self.ws.color_range())
        return scene.shaded_points(item, item.points[idx] - item.origin)
