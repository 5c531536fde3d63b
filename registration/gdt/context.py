"""What every PMI item of a part needs while it is judged: the features by face, the scan, and the
datums and datum frames set up on the scan (each a value, or why not; cached)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import Outcome
from scanqc.registration.gdt import datums as dat
from scanqc.registration.gdt import features as feats


class Context:
    """What every PMI item needs: the features by face, the scan, the datum frames (cached)."""

    def __init__(
        self,
        X,
        dev,
        features,
        mesh,
        surface,
        spacing,
        pmi,
        fit_u,
        form_filter: int = 0,
        standard: str = "iso",
        size_methods: dict | None = None,
    ):
        self.X, self.dev, self.features, self.mesh, self.surface, self.pmi = X, dev, features, mesh, surface, pmi
        self.standard = standard  # "iso" (least-squares sizes) or "asme" (actual mating envelopes)
        self.size_methods = dict(size_methods or {})  # a size's name -> the method named for it
        self.form_filter = int(form_filter)  # the low-pass before form zones (straightness's line elements too)
        self.fit_u = float(fit_u)  # the best fit's residual RMS: the uncertainty of a best-fit profile
        self.by_face = {fc: f for f in features for fc in f.faces}
        self.spacing = spacing
        self._frames: dict = {}

    def features_of(self, faces) -> list:
        seen, out = set(), []
        for fc in faces:
            f = self.by_face.get(fc)
            if f is not None and f.id not in seen:
                seen.add(f.id)
                out.append(f)
        return out

    def points(self, fs) -> NDArray:
        return np.concatenate([f.points for f in fs]) if fs else np.zeros(0, np.int64)

    def datum(self, letter: str):
        """(nominal geom, measured geom, u) of one datum, or why it cannot be set up."""
        d = self.pmi.datums.get(letter)
        if d is None:
            return _no_datum(f"datum {letter} is not defined in the file", letter)
        if d.areas:  # area and line targets: the scan's points inside them, not the whole face
            return self._areas(letter, d.areas, d.faces)
        if not d.faces and d.targets:
            return self._targets(letter, np.array(d.targets, float))
        fs = self.features_of(d.faces)
        if not fs:
            return _no_datum(f"datum {letter}: its datum feature is not linked to B-rep faces in the file", letter)
        f = fs[0]
        if f.kind == "plane" and len(fs) == 2 and fs[1].kind == "plane":
            return self._center_plane(letter, fs)
        nom = dat.nominal_geom(f.kind, f.nominal)
        P = self.X[self.points(fs)]
        if nom is None or len(P) < feats.MIN_POINTS.get(f.kind, 10):
            why = "too few scan points on its feature" if nom else f"a {f.kind} cannot be a datum here"
            return _no_datum(f"datum {letter}: {why}", letter)
        meas, u = dat.simulate(f.kind, P, f.nominal)
        return Outcome.of((nom, meas, u))

    def _targets(self, letter, T):
        """A datum set up by point targets (datums.target_datum): on faces that face one way (within 10
        degrees), or on two opposed ones (the datum then the plane centred between them)."""
        N = self.surface.outward_normals(T)
        same, opposed = N @ N[0] > np.cos(np.radians(10.0)), N @ N[0] < -np.cos(np.radians(10.0))
        offsets = None
        if not same.all():
            if not (same | opposed).all():
                return _no_datum(
                    f"datum {letter}: its {len(T)} point targets lie on faces that face more than two ways", letter
                )
            n = N[same].mean(0) - N[opposed].mean(0)
            n /= np.linalg.norm(n)
            mid = (T[same].mean(0) + T[opposed].mean(0)) / 2
            offsets = -np.outer((T - mid) @ n, n)  # each target onto the centre plane
            N = np.array([n])
        nom, meas, u = dat.target_datum(T, N.mean(0), self.X, max(6 * self.spacing, 5e-3 * self._size()), offsets)
        if meas is None:
            return _no_datum(f"datum {letter}: too few scan points at its targets", letter)
        return Outcome.of((nom, meas, u))

    def _areas(self, letter, areas, faces=()):
        """A datum set up by area or line targets on one plane: the plane simulated on the scan's points inside
        the targets: those of the face the targets lie on when the file links it, else those within a few point
        spacings of the target's plane."""
        n0 = np.asarray(areas[0].normal, float)
        if any(abs(float(np.asarray(a.normal) @ n0)) < np.cos(np.radians(10.0)) for a in areas):
            return _no_datum(f"datum {letter}: its area targets do not lie on one plane", letter)
        on = self.points(self.features_of(faces)) if faces else np.arange(len(self.X))
        band = np.inf if faces else 3 * self.spacing  # on the face: its outline decides
        inside = np.zeros(len(on), bool)
        for a in areas:
            inside |= a.contains(self.X[on], band)
        P = self.X[on[inside]]
        if len(P) < 10:
            return _no_datum(f"datum {letter}: {len(P)} scan points inside its {len(areas)} target area(s)", letter)
        centre = np.mean([a.center for a in areas], axis=0)
        out = self.surface.outward_normals(centre[None])[0]
        n = n0 if n0 @ out >= 0 else -n0
        nom = dat.DatumGeom("plane", centre, n)
        meas, u = dat.simulate("plane", P, {"point": centre, "normal": n})
        return Outcome.of((nom, meas, u))

    def _center_plane(self, letter, fs):
        a, b = fs
        if a.fit is None or b.fit is None:
            return _no_datum(f"datum {letter}: too few scan points on its feature", letter)
        na, nb = a.nominal["normal"], b.nominal["normal"]
        if na @ nb > 1 - 1e-9:  # one plane cut into two faces (a datum feature of two coplanar faces)
            return self._coplanar(letter, fs)
        if na @ nb > -1 + 1e-9:
            return _no_datum(f"datum {letter}: two planes that are not opposed cannot be a datum here", letter)
        mid = lambda p, q: (np.asarray(p) + np.asarray(q)) / 2  # noqa: E731
        nom = dat.DatumGeom("plane", mid(a.nominal["point"], b.nominal["point"]), na)
        ma, mb = a.fit.params, b.fit.params
        n = ma["normal"] - mb["normal"]
        meas = dat.DatumGeom("plane", mid(ma["point"], mb["point"]), n / np.linalg.norm(n))
        return Outcome.of((nom, meas, float(np.hypot(a.fit.u["location"], b.fit.u["location"]) / 2)))

    def _coplanar(self, letter, fs):
        """A datum plane whose feature is two faces of one plane: simulated on both faces' points together."""
        a, b = fs
        n = np.asarray(a.nominal["normal"], float)
        gap = abs(float((np.asarray(b.nominal["point"]) - np.asarray(a.nominal["point"])) @ n))
        if gap > 1e-6 * self._size():
            return _no_datum(f"datum {letter}: two parallel planes {gap:.4g} apart cannot be one datum here", letter)
        P = self.X[self.points(fs)]
        if len(P) < feats.MIN_POINTS.get("plane", 10):
            return _no_datum(f"datum {letter}: too few scan points on its feature", letter)
        centre = (np.asarray(a.nominal["point"], float) + np.asarray(b.nominal["point"], float)) / 2
        meas, u = dat.simulate("plane", P, {"point": centre, "normal": n})
        return Outcome.of((dat.DatumGeom("plane", centre, n), meas, u))

    def _size(self) -> float:
        return float(np.linalg.norm(np.ptp(self.mesh.vertices, axis=0)))

    def frame(self, letters: tuple[str, ...]):
        """(T moving the scan onto the datums, u of the datums, free dofs, the datums) or why not."""
        if letters in self._frames:
            return self._frames[letters]
        outcomes = [self.datum(a) for a in letters]
        bad = next((g for g in outcomes if not g.ok), None)
        if bad is not None:
            self._frames[letters] = bad
            return bad
        got = [g.value for g in outcomes]
        Rn, on, free = dat.frame([g[0] for g in got])
        Rm, om, _ = dat.frame([g[1] for g in got], fallback=(Rn, on))
        T = dat.align_transform((Rn, on), (Rm, om))
        res = Outcome.of((T, float(np.sqrt(sum(g[2] ** 2 for g in got))), free, got))
        self._frames[letters] = res
        return res


def _no_datum(message: str, letter: str) -> Outcome:
    return Outcome.refused("datum_undefined", message, datum=letter)
