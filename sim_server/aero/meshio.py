"""Readers and writers for triangle meshes: STL (ASCII and binary) and Wavefront OBJ.

Triangles are (M, 3, 3) arrays of corner coordinates in the file's length unit times
``scale_m`` (e.g. 1e-3 for a CAD file in millimetres), counter-clockwise seen from
outside (the STL and OBJ convention). OBJ polygons are fan-triangulated. Normals
stored in the files are ignored: the winding defines the outward normal.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class MeshFormatError(ValueError):
    """A mesh file cannot be parsed (the text names the file and line)."""


def _check_triangles(tri: FloatArray, where: str) -> FloatArray:
    if tri.ndim != 3 or tri.shape[1:] != (3, 3) or tri.shape[0] == 0:
        raise MeshFormatError(f"{where}: no triangles found")
    if not np.all(np.isfinite(tri)):
        raise MeshFormatError(f"{where}: non-finite vertex coordinates")
    return tri


def read_stl(path: str | Path, scale_m: float = 1.0) -> FloatArray:
    """Read an ASCII or binary STL file → (M, 3, 3) triangles [m]."""
    p = Path(path)
    raw = p.read_bytes()
    if len(raw) >= 84:
        (count,) = struct.unpack_from("<I", raw, 80)
        if len(raw) == 84 + 50 * count and count > 0:
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
            arr = np.frombuffer(raw, dtype=rec, count=count, offset=84)
            return _check_triangles(arr["v"].astype(np.float64) * scale_m, str(p))
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        raise MeshFormatError(f"{p}: neither a binary STL (size mismatch) nor ASCII") from exc
    if not text.lstrip().lower().startswith("solid"):
        raise MeshFormatError(f"{p}: ASCII STL must start with 'solid'")
    verts: list[list[float]] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        parts = line.split()
        if parts and parts[0].lower() == "vertex":
            if len(parts) != 4:
                raise MeshFormatError(f"{p}:{lineno}: 'vertex' needs 3 coordinates")
            try:
                verts.append([float(x) for x in parts[1:]])
            except ValueError as exc:
                raise MeshFormatError(f"{p}:{lineno}: bad number in {line.strip()!r}") from exc
    if len(verts) % 3 != 0:
        raise MeshFormatError(f"{p}: vertex count {len(verts)} is not a multiple of 3")
    tri = np.array(verts, dtype=np.float64).reshape(-1, 3, 3) * scale_m
    return _check_triangles(tri, str(p))


def write_stl(path: str | Path, triangles: FloatArray, *, binary: bool = True,
              name: str = "vleo_hil") -> Path:
    """Write (M, 3, 3) triangles as a binary (default) or ASCII STL; returns the path."""
    tri = _check_triangles(np.asarray(triangles, dtype=np.float64), "triangles")
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    p = Path(path)
    if binary:
        rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
        arr = np.zeros(len(tri), dtype=rec)
        arr["n"], arr["v"] = n, tri
        header = name.encode("ascii")[:80].ljust(80, b" ")
        p.write_bytes(header + struct.pack("<I", len(tri)) + arr.tobytes())
    else:
        lines = [f"solid {name}"]
        for t, nn in zip(tri, n, strict=True):
            lines.append(f"  facet normal {nn[0]:.17g} {nn[1]:.17g} {nn[2]:.17g}")
            lines.append("    outer loop")
            lines.extend(f"      vertex {v[0]:.17g} {v[1]:.17g} {v[2]:.17g}" for v in t)
            lines.append("    endloop")
            lines.append("  endfacet")
        lines.append(f"endsolid {name}")
        p.write_text("\n".join(lines) + "\n")
    return p


def read_obj(path: str | Path, scale_m: float = 1.0) -> FloatArray:
    """Read the vertices and faces of a Wavefront OBJ → (M, 3, 3) triangles [m].

    Faces may be polygons (fan-triangulated) and use ``v``, ``v/vt``, ``v//vn`` or
    ``v/vt/vn`` references, 1-based or negative (relative).
    """
    p = Path(path)
    verts: list[list[float]] = []
    tris: list[list[int]] = []
    for lineno, line in enumerate(p.read_text().splitlines(), 1):
        parts = line.split("#", 1)[0].split()
        if not parts:
            continue
        try:
            if parts[0] == "v":
                if len(parts) < 4:
                    raise MeshFormatError(f"{p}:{lineno}: 'v' needs 3 coordinates")
                verts.append([float(x) for x in parts[1:4]])
            elif parts[0] == "f":
                if len(parts) < 4:
                    raise MeshFormatError(f"{p}:{lineno}: 'f' needs at least 3 vertices")
                idx = []
                for ref in parts[1:]:
                    k = int(ref.split("/")[0])
                    k = k - 1 if k > 0 else len(verts) + k
                    if not 0 <= k < len(verts):
                        raise MeshFormatError(f"{p}:{lineno}: vertex index {ref} out of range")
                    idx.append(k)
                tris.extend([idx[0], idx[i], idx[i + 1]] for i in range(1, len(idx) - 1))
        except ValueError as exc:
            if isinstance(exc, MeshFormatError):
                raise
            raise MeshFormatError(f"{p}:{lineno}: bad number in {line.strip()!r}") from exc
    if not tris:
        raise MeshFormatError(f"{p}: no faces")
    v = np.array(verts, dtype=np.float64)
    return _check_triangles(v[np.array(tris)] * scale_m, str(p))


def write_obj(path: str | Path, triangles: FloatArray) -> Path:
    """Write (M, 3, 3) triangles as an OBJ with shared (deduplicated) vertices."""
    tri = _check_triangles(np.asarray(triangles, dtype=np.float64), "triangles")
    uniq, inv = np.unique(tri.reshape(-1, 3), axis=0, return_inverse=True)
    faces = inv.reshape(-1, 3) + 1
    lines = ["# vleo-hil aero mesh"]
    lines.extend(f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in uniq)
    lines.extend(f"f {a} {b} {c}" for a, b, c in faces)
    p = Path(path)
    p.write_text("\n".join(lines) + "\n")
    return p


def read_mesh(path: str | Path, scale_m: float = 1.0) -> FloatArray:
    """Read an STL or OBJ file by extension → (M, 3, 3) triangles [m]."""
    suffix = Path(path).suffix.lower()
    if suffix == ".stl":
        return read_stl(path, scale_m)
    if suffix == ".obj":
        return read_obj(path, scale_m)
    raise MeshFormatError(f"{path}: unknown mesh format {suffix!r} (use .stl or .obj)")
