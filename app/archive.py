"""A zip of an RGB-D sequence (an upload, a file picked in the UI) unpacked safely: member names
never leave the folder (no absolute paths, no "..", no links), and the unpacked size and count
are capped before anything is written, whatever the archive's headers claim."""

from __future__ import annotations

import zipfile
from pathlib import Path, PurePosixPath

from scanqc.registration import InputError

MAX_FILES = 20_000


def extract_zip(path: Path, dest: Path, *, max_bytes: int, kind: str = "rgbd") -> Path:
    """Unpack ``path`` into ``dest`` and return the sequence's folder: for an RGB-D sequence the one holding
    ``depth/`` or ``depth.txt``, for LiDAR frames (``kind="frames"``) the one holding the most frame files (the
    archive's root or a folder inside it)."""
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise InputError(f"not a readable zip ({exc})", path=str(path)) from None
    with zf:
        members = [m for m in zf.infolist() if not m.is_dir()]
        if len(members) > MAX_FILES:
            raise InputError(f"the zip holds {len(members)} files (at most {MAX_FILES})", path=str(path))
        for m in members:
            p = PurePosixPath(m.filename)
            if p.is_absolute() or ".." in p.parts or (m.external_attr >> 16) & 0o170000 == 0o120000:
                raise InputError(f"the zip member {m.filename!r} would leave its folder (or is a link)", path=str(path))
        names = [m.filename for m in members]
        why = layout_problem(names) if kind == "rgbd" else frames_problem(names)
        if why:  # refused from the member list: nothing inflated
            raise InputError(why, path=str(path))
        total = 0
        dest.mkdir(parents=True, exist_ok=True)
        for m in members:
            target = dest / PurePosixPath(m.filename)
            target.parent.mkdir(parents=True, exist_ok=True)
            with zf.open(m) as src, open(target, "wb") as out:
                while chunk := src.read(1 << 20):  # counted while inflating: a lying header changes nothing
                    total += len(chunk)
                    if total > max_bytes:
                        raise InputError(f"the zip unpacks to more than {max_bytes / 2**20:.0f} MB", path=str(path))
                    out.write(chunk)
    if kind == "frames":
        return dest / frames_folder(names)
    for d in [dest, *sorted(p for p in dest.rglob("*") if p.is_dir())]:
        if (d / "depth").is_dir() or (d / "depth.txt").exists():
            return d
    raise InputError("no RGB-D sequence in the zip: no depth/ folder and no depth.txt", path=str(path))


IMAGES = (".png", ".jpg", ".jpeg")


def layout_problem(names: list[str]) -> str:
    """Why the zip's member list holds no RGB-D sequence ("" when one folder does): the TUM layout (rgb.txt
    and depth.txt) or the Redwood one (depth/ images, as many color/ images when there are any, a camera
    JSON). Judged on the names alone, before anything is inflated."""
    folders: dict[PurePosixPath, dict] = {}
    for name in names:
        p = PurePosixPath(name)
        for parent, child in ((p.parent, p), (p.parent.parent, p.parent)):
            d = folders.setdefault(parent, {"files": set(), "depth": 0, "color": 0, "json": 0})
            if child is p:
                d["files"].add(p.name)
                d["json"] += p.suffix.lower() == ".json"
            elif child.name in ("depth", "color") and p.suffix.lower() in IMAGES:
                d[child.name] += 1
    whys = []
    for where, d in sorted(folders.items(), key=lambda kv: len(kv[0].parts)):
        label = "the zip's root" if str(where) in ("", ".") else f"{where}/"
        if {"rgb.txt", "depth.txt"} <= d["files"]:
            return ""
        if d["depth"]:
            if d["color"] and d["color"] != d["depth"]:
                whys.append(f"{label}: {d['color']} colour and {d['depth']} depth images: they must pair up")
            elif not d["json"]:
                whys.append(f"{label}: depth/ images but no camera JSON beside them")
            else:
                return ""
    if whys:
        return "no usable RGB-D sequence in the zip: " + "; ".join(whys)
    return "no RGB-D sequence in the zip: no depth/ folder of images (Redwood layout) and no rgb.txt + depth.txt (TUM)"


def frames_folder(names: list[str]) -> PurePosixPath:
    """The member folder holding the most LiDAR frame files."""
    from scanqc.registration.sequence.frames import FORMATS

    counts: dict[PurePosixPath, int] = {}
    for n in names:
        p = PurePosixPath(n)
        if p.suffix.lower() in FORMATS:
            counts[p.parent] = counts.get(p.parent, 0) + 1
    return max(counts, key=lambda k: counts[k]) if counts else PurePosixPath(".")


def frames_problem(names: list[str]) -> str:
    """Why the zip holds no LiDAR sequence ("" when a folder holds two frames or more)."""
    from scanqc.registration.sequence.frames import FORMATS

    n = sum(PurePosixPath(x).suffix.lower() in FORMATS for x in names)
    return "" if n >= 2 else f"no LiDAR sequence in the zip: {n} frame file(s) ({', '.join(FORMATS)})"
