"""A corpus of bad input files, made on the spot (nothing downloaded, nothing large kept in the
repository): what a careless or hostile user hands ScanQC. ``python -m tests.badfiles DIR`` writes
it; the tests use :func:`make_corpus`.

Each entry is (file name, bytes, what must happen): ``"refused"`` (exit 2 / InputError, one line that
names the file and never quotes its content) or ``"either"`` (refused, or read and then judged).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SECRET = "hunter2"  # must never appear in an error message


def _ply_binary(points: np.ndarray, *, declared: str, actual: str = "<") -> bytes:
    head = (
        f"ply\nformat {declared} 1.0\nelement vertex {len(points)}\nproperty float x\nproperty float y\n"
        "property float z\nend_header\n"
    ).encode()
    return head + np.ascontiguousarray(points, dtype=actual + "f4").tobytes()


def _nested_step(depth: int) -> bytes:
    """A Part 21 file whose one entity nests parentheses ``depth`` deep (a few hundred KB)."""
    head = (
        "ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION(('x'),'2;1');\nFILE_NAME('x','',(''),(''),'','','');\n"
        "FILE_SCHEMA(('AUTOMOTIVE_DESIGN'));\nENDSEC;\nDATA;\n"
    )
    return (
        head + "#1=PRODUCT_DEFINITION_CONTEXT('x'," + "(" * depth + ")" * depth + ");\nENDSEC;\nEND-ISO-10303-21;\n"
    ).encode()


def _bunny(n: int = 5000) -> np.ndarray:
    from scanqc.registration import load_points

    P = load_points(ROOT / "samples" / "bunny" / "bun000.ply").points
    return P[np.random.default_rng(0).choice(len(P), n, replace=False)]


def corpus() -> list[tuple[str, bytes, str]]:
    P = _bunny()
    line = np.random.default_rng(1).uniform(0, 1, (2000, 1)) * np.array([[1.0, 2.0, 3.0]])
    rows = lambda A: "".join(f"{a:.6f} {b:.6f} {c:.6f}\n" for a, b, c in A).encode()  # noqa: E731
    return [
        ("empty.ply", b"", "refused"),
        ("not_a_ply.ply", b"hello world\n" * 10, "refused"),
        ("wrong_byte_order.ply", _ply_binary(P, declared="binary_big_endian"), "refused"),
        ("truncated.ply", _ply_binary(P, declared="binary_little_endian")[:-5000], "refused"),
        (
            "huge_count_binary.ply",
            b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\n"
            b"property float y\nproperty float z\nend_header\n" + b"\0" * 1200,
            "refused",
        ),
        (
            "huge_count_ascii.ply",
            b"ply\nformat ascii 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\n"
            b"property float z\nend_header\n" + rows(P[:50]),
            "refused",
        ),
        (
            "bad_ascii_values.ply",
            b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            b"end_header\n1 2 3\n4 " + SECRET.encode() + b" 6\n7 8 9\n",
            "refused",
        ),
        ("secret.xyz", f"password={SECRET}\n".encode() * 3 + rows(P[:100]) + f"x {SECRET} z\n".encode(), "refused"),
        ("one_endless_line.xyz", b"1.0 2.0 3.0 " * 300_000, "refused"),
        ("all_nan.xyz", b"nan nan nan\n" * 100, "refused"),
        ("two_columns.csv", b"1,2\n3,4\n5,6\n", "refused"),
        ("garbage.step", np.random.default_rng(2).integers(0, 256, 4000, dtype=np.uint8).tobytes(), "refused"),
        ("nested.step", _nested_step(100_000), "refused"),  # crashed OpenCascade's parser (SIGSEGV) before
        ("garbage.stl", b"solid x\n facet normal 0 0 1\n  outer loop\n   vertex 1 2\n", "refused"),
        (
            "pickle.npy",
            b"\x93NUMPY\x01\x00v\x00{'descr': '|O', 'fortran_order': False, 'shape': (3,), }"
            + b" " * 50
            + b"\n"
            + b"\x80\x04\x95",
            "refused",
        ),
        (
            "short.pcd",
            b"# .PCD v0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 100\nHEIGHT 1\nPOINTS 100\n"
            b"DATA binary\n" + b"\0" * 40,
            "refused",
        ),
        (
            "text.pcd",
            b"# .PCD v0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n"
            + f"1 2 3\n{SECRET} 5 6\n7 8 9\n".encode(),
            "refused",
        ),
        ("collinear.xyz", rows(line), "either"),
        ("a_few_points.xyz", rows(P[:12]), "either"),
    ]


def make_corpus(folder: Path) -> dict[str, tuple[Path, str]]:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, data, expect in corpus():
        (folder / name).write_bytes(data)
        out[name] = (folder / name, expect)
    return out


if __name__ == "__main__":
    for _name, (path, expect) in make_corpus(Path(sys.argv[1] if len(sys.argv) > 1 else "badfiles")).items():
        print(f"{expect:<8} {path}")
