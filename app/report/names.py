"""What an inspector calls things: a feature by its type, size and place ("hole ⌀20.000 at x 30.0, y 45.0")
rather than an internal id, a GD&T item by its feature control frame ("⌖ | ⌀0.7500 Ⓜ | A | B | C"), a size by
its limits and the share of its tolerance used. On the JSON form of an inspection (summary.json's dicts), so
the UI's tables and the report's say the same."""

from __future__ import annotations

import math

SYMBOLS = {
    "flatness": "⏥",
    "straightness": "⏤",
    "circularity": "○",
    "cylindricity": "⌭",
    "parallelism": "∥",
    "perpendicularity": "⟂",
    "angularity": "∠",
    "position": "⌖",
    "concentricity": "◎",
    "coaxiality": "◎",
    "symmetry": "⌯",
    "profile_of_line": "⌒",
    "profile_of_surface": "⌓",
    "circular_runout": "↗",
    "total_runout": "⌰",
}
MATERIAL = {"M": "Ⓜ", "L": "Ⓛ"}
_AXES = "xyz"


def frame_cells(g: dict) -> list[str]:
    """The feature control frame's compartments: symbol, the zone (⌀ for a cylindrical one, the material
    modifier), then each datum letter in order of precedence."""
    zone = ("⌀" if g.get("zone_diameter") else "") + f"{g['tolerance']:.4f}"
    if g.get("material"):
        zone += " " + MATERIAL.get(g["material"], g["material"])
    return [SYMBOLS.get(g["kind"], g["kind"]), zone, *g.get("datums", [])]


def frame_text(g: dict) -> str:
    mods = ["all around" for m in g.get("modifiers", []) if m == "all_around"]
    return " | ".join(frame_cells(g)) + "".join(f" ({m})" for m in mods)


def frame_ascii(g: dict, *, kind: bool = True) -> str:
    """The frame in plain words, for a page set in standard fonts: "position | dia 0.7500 (M) | A | B | C"
    (without its kind when the name beside it says it)."""
    zone = ("dia " if g.get("zone_diameter") else "") + f"{g['tolerance']:.4f}"
    if g.get("material"):
        zone += f" ({g['material']})"
    mods = "".join(" (all around)" for m in g.get("modifiers", []) if m == "all_around")
    head = [g["kind"].replace("_", " ")] if kind else []
    return " | ".join([*head, zone, *g.get("datums", [])]) + mods


def ascii_text(s: str) -> str:
    """A name for a page set in the standard fonts: the diameter and degree signs spelt out."""
    return s.replace("⌀", "dia ").replace("°", " deg")


def tolerance_used(g: dict) -> float | None:
    """A GD&T value as a percentage of its zone (with any bonus): 100 % is the limit."""
    tol, value = g.get("tolerance_applied", g["tolerance"]), g.get("measured")
    return None if value is None or not tol else 100.0 * value / tol


def size_limits(d: dict) -> tuple[float, float] | None:
    if d.get("lower") is None or d.get("upper") is None:
        return None
    return d["nominal"] - d["lower"], d["nominal"] + d["upper"]


def size_used(d: dict) -> float | None:
    """A size's deviation from nominal as a percentage of the tolerance on its side (100 %: at the limit;
    a side with no tolerance, as in 35 +0.2/-0, is at its limit at nominal: any step that way is past it)."""
    if d.get("measured") is None or size_limits(d) is None:
        return None
    dev = d["measured"] - d["nominal"]
    side = d["upper"] if dev >= 0 else d["lower"]
    if side > 0:
        return 100.0 * abs(dev) / side
    return 100.0 if dev == 0 else math.inf


def _place(point, direction=None) -> str:
    """The coordinates that say where a feature is: those across an axis-aligned direction, else all three."""
    p = [float(v) for v in point]
    if direction is not None:
        d = [abs(float(v)) for v in direction]
        k = max(range(3), key=lambda i: d[i])
        if d[k] > 0.999:
            return ", ".join(f"{_AXES[i]} {p[i]:.1f}" for i in range(3) if i != k)
    return ", ".join(f"{_AXES[i]} {p[i]:.1f}" for i in range(3))


def feature_name(f: dict) -> str:
    """A feature as an inspector names it: its type, its size and where it is (CAD frame)."""
    n, kind = f.get("nominal") or {}, f["type"]
    if kind == "cylinder" and "diameter" in n:
        what = "hole" if f.get("internal") else "cylinder"
        return f"{what} ⌀{n['diameter']:.3f} at {_place(n['axis_point'], n['axis_dir'])}"
    if kind == "plane" and "normal" in n:
        d = [float(v) for v in n["normal"]]
        k = max(range(3), key=lambda i: abs(d[i]))
        if abs(d[k]) > 0.999:
            return f"plane {_AXES[k]} = {float(n['point'][k]):.3f} (facing {'+' if d[k] > 0 else '-'}{_AXES[k]})"
        return f"plane at {_place(n['point'])}"
    if kind == "sphere" and "diameter" in n:
        return f"sphere ⌀{n['diameter']:.3f} at {_place(n['center'])}"
    if kind == "cone" and "half_angle" in n:
        return f"cone {2 * n['half_angle']:.1f}° at {_place(n['apex'], n.get('axis_dir'))}"
    return f"{kind} (faces {' '.join(map(str, f.get('faces', [])))})"


def feature_names(summ: dict) -> dict[str, str]:
    """Feature id -> its name; features that would read the same (two faces of one plane, cut apart) are
    numbered in the part's order: "plane y = -225.000 (facing -y) (1)", "... (2)"."""
    names = {f["id"]: feature_name(f) for f in summ.get("features", [])}
    total: dict[str, int] = {}
    for v in names.values():
        total[v] = total.get(v, 0) + 1
    seen: dict[str, int] = {}
    out = {}
    for k, v in names.items():
        seen[v] = seen.get(v, 0) + 1
        out[k] = f"{v} ({seen[v]})" if total[v] > 1 else v
    return out
