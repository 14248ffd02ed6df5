"""Flat panels of a spacecraft surface, as used by the free-molecular panel method.

A :class:`Panels` set holds N flat convex panels (triangles or planar quadrilaterals),
each with its centroid, outward unit normal and area in body axes, plus the set of
*occluder* triangles used for self-shadowing (see docs/aero.md). Triangles are stored
as degenerate quads whose fourth vertex repeats the third, so every panel has four
vertices: ``vertices_B_m`` has shape (N, 4, 3).

Panels are made by :func:`sim_server.aero.geometry.mesh_geometry` (the data-file
platform) or :func:`Panels.from_triangles` (an STL/OBJ mesh).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class PanelError(ValueError):
    """A panel set is malformed (the text says which array and why)."""


@dataclass(frozen=True, eq=False)
class Panels:
    """N flat panels in body axes and the occluder triangles for shadowing.

    Attributes:
        vertices_B_m: (N, 4, 3) panel corners [m], counter-clockwise seen from outside
            (a triangle repeats its third vertex).
        centroid_B_m: (N, 3) area centroids [m].
        normal_B: (N, 3) outward unit normals [-].
        area_m2: (N,) areas [m²].
        part_id: (N,) index into ``part_names`` of the part each panel belongs to.
        part_names: names of the parts (e.g. "body", "intake", "wing_fwd").
        occluders_B_m: (M, 3, 3) triangles [m] that can hide panels from the flow.
        A_ref_m2: reference area A_f [m²] for the coefficients.
        L_ref_m: reference length L [m] for the torque coefficients.
    """

    vertices_B_m: FloatArray
    centroid_B_m: FloatArray
    normal_B: FloatArray
    area_m2: FloatArray
    part_id: IntArray
    part_names: tuple[str, ...]
    occluders_B_m: FloatArray
    A_ref_m2: float = 0.03
    L_ref_m: float = 0.2
    meta: dict[str, str] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        n = self.area_m2.shape[0] if self.area_m2.ndim == 1 else -1
        checks = [
            ("vertices_B_m", self.vertices_B_m, (n, 4, 3)),
            ("centroid_B_m", self.centroid_B_m, (n, 3)),
            ("normal_B", self.normal_B, (n, 3)),
            ("area_m2", self.area_m2, (n,)),
            ("part_id", self.part_id, (n,)),
        ]
        if n <= 0:
            raise PanelError(f"area_m2 must be a non-empty 1-D array, got {self.area_m2.shape}")
        for name, arr, shape in checks:
            if arr.shape != shape:
                raise PanelError(f"{name} has shape {arr.shape}, expected {shape}")
            if not np.all(np.isfinite(arr)):
                raise PanelError(f"{name} contains non-finite values")
        if self.occluders_B_m.ndim != 3 or self.occluders_B_m.shape[1:] != (3, 3):
            raise PanelError(
                f"occluders_B_m has shape {self.occluders_B_m.shape}, expected (M, 3, 3)"
            )
        if np.any(self.area_m2 <= 0.0):
            raise PanelError(f"area_m2 has {int(np.sum(self.area_m2 <= 0))} non-positive areas")
        if np.any(np.abs(np.linalg.norm(self.normal_B, axis=1) - 1.0) > 1e-9):
            raise PanelError("normal_B rows must be unit vectors")
        if self.part_id.min() < 0 or self.part_id.max() >= len(self.part_names):
            raise PanelError("part_id indexes outside part_names")
        if not (self.A_ref_m2 > 0.0 and self.L_ref_m > 0.0):
            raise PanelError(
                f"A_ref_m2 and L_ref_m must be positive, got {self.A_ref_m2}, {self.L_ref_m}"
            )

    @property
    def n_panels(self) -> int:
        """Number of panels N."""
        return int(self.area_m2.shape[0])

    def select(self, parts: list[str] | tuple[str, ...]) -> Panels:
        """Panels of the named parts only (occluders unchanged: they still cast shadows)."""
        unknown = [p for p in parts if p not in self.part_names]
        if unknown:
            raise PanelError(f"unknown part(s) {unknown}; parts are {list(self.part_names)}")
        ids = [self.part_names.index(p) for p in parts]
        keep = np.isin(self.part_id, ids)
        return Panels(
            vertices_B_m=self.vertices_B_m[keep],
            centroid_B_m=self.centroid_B_m[keep],
            normal_B=self.normal_B[keep],
            area_m2=self.area_m2[keep],
            part_id=self.part_id[keep],
            part_names=self.part_names,
            occluders_B_m=self.occluders_B_m,
            A_ref_m2=self.A_ref_m2,
            L_ref_m=self.L_ref_m,
            meta=dict(self.meta),
        )

    def triangles_B_m(self) -> FloatArray:
        """All panels as triangles (M, 3, 3) [m] (a quad gives two)."""
        v = self.vertices_B_m
        is_tri = np.all(v[:, 3] == v[:, 2], axis=1)
        tri = [v[:, [0, 1, 2]]]
        quads = v[~is_tri]
        tri.append(quads[:, [0, 2, 3]])
        return np.concatenate(tri, axis=0)

    @staticmethod
    def from_triangles(
        triangles_B_m: FloatArray,
        *,
        max_edge_m: float | None = None,
        part_id: IntArray | None = None,
        part_names: tuple[str, ...] = ("mesh",),
        A_ref_m2: float = 0.03,
        L_ref_m: float = 0.2,
        min_area_m2: float = 1e-14,
    ) -> Panels:
        """Panels from a triangle soup (e.g. an STL), outward normals from the winding.

        Args:
            triangles_B_m: (M, 3, 3) triangle corners [m], counter-clockwise seen from
                outside (the STL/OBJ convention).
            max_edge_m: if given, each triangle is split uniformly into k² similar
                triangles so that no edge exceeds this length [m] (shadowing resolution);
                the original triangles stay the occluders.
            part_id: (M,) part index per triangle (default all 0).
            part_names: names of the parts.
            A_ref_m2, L_ref_m: reference area [m²] and length [m].
            min_area_m2: triangles smaller than this [m²] are dropped as degenerate.
        """
        tri = np.asarray(triangles_B_m, dtype=float)
        if tri.ndim != 3 or tri.shape[1:] != (3, 3) or tri.shape[0] == 0:
            raise PanelError(f"triangles_B_m must have shape (M, 3, 3), got {tri.shape}")
        if not np.all(np.isfinite(tri)):
            raise PanelError("triangles_B_m contains non-finite values")
        pid = np.zeros(tri.shape[0], dtype=np.int64) if part_id is None else np.asarray(part_id)
        if pid.shape != (tri.shape[0],):
            raise PanelError(f"part_id has shape {pid.shape}, expected ({tri.shape[0]},)")
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = 0.5 * np.linalg.norm(cross, axis=1)
        good = area > min_area_m2
        if not np.any(good):
            raise PanelError("all triangles are degenerate (zero area)")
        occluders = tri[good]
        tri, pid = tri[good], pid[good].astype(np.int64)
        if max_edge_m is not None:
            if not max_edge_m > 0.0:
                raise PanelError(f"max_edge_m must be positive, got {max_edge_m}")
            tri, pid = _subdivide_triangles(tri, pid, max_edge_m)
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(cross, axis=1)
        verts = np.concatenate([tri, tri[:, 2:3]], axis=1)
        return Panels(
            vertices_B_m=verts,
            centroid_B_m=tri.mean(axis=1),
            normal_B=cross / norm[:, None],
            area_m2=0.5 * norm,
            part_id=pid,
            part_names=tuple(part_names),
            occluders_B_m=occluders,
            A_ref_m2=float(A_ref_m2),
            L_ref_m=float(L_ref_m),
        )


def _subdivide_triangles(
    tri: FloatArray, pid: IntArray, max_edge_m: float
) -> tuple[FloatArray, IntArray]:
    """Split each triangle into k² congruent triangles, k = ceil(longest edge / max_edge)."""
    out: list[FloatArray] = []
    out_id: list[int] = []
    for t, p in zip(tri, pid, strict=True):
        edges = np.linalg.norm(t - np.roll(t, 1, axis=0), axis=1)
        k = max(1, int(np.ceil(edges.max() / max_edge_m - 1e-12)))
        a, b, c = t
        e1, e2 = (b - a) / k, (c - a) / k
        for i in range(k):
            for j in range(k - i):
                p0 = a + i * e1 + j * e2
                out.append(np.array([p0, p0 + e1, p0 + e2]))
                out_id.append(int(p))
                if j < k - i - 1:
                    out.append(np.array([p0 + e1, p0 + e1 + e2, p0 + e2]))
                    out_id.append(int(p))
    return np.array(out), np.array(out_id, dtype=np.int64)


def quads_to_panels(
    quads_B_m: FloatArray,
    part_id: IntArray,
    part_names: tuple[str, ...],
    occluders_B_m: FloatArray,
    A_ref_m2: float,
    L_ref_m: float,
) -> Panels:
    """Panels from planar convex quads (K, 4, 3), counter-clockwise seen from outside."""
    q = np.asarray(quads_B_m, dtype=float)
    # Area vector of a planar polygon: ½ Σ v_i × v_{i+1}; for a quad ½ (d1 × d2).
    area_vec = 0.5 * np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 1])
    area = np.linalg.norm(area_vec, axis=1)
    return Panels(
        vertices_B_m=q,
        centroid_B_m=_quad_centroid(q),
        normal_B=area_vec / area[:, None],
        area_m2=area,
        part_id=np.asarray(part_id, dtype=np.int64),
        part_names=part_names,
        occluders_B_m=occluders_B_m,
        A_ref_m2=A_ref_m2,
        L_ref_m=L_ref_m,
    )


def _quad_centroid(q: FloatArray) -> FloatArray:
    """Area centroid of planar convex quads: area-weighted centroids of two triangles."""
    t1 = q[:, [0, 1, 2]]
    t2 = q[:, [0, 2, 3]]
    a1 = 0.5 * np.linalg.norm(np.cross(t1[:, 1] - t1[:, 0], t1[:, 2] - t1[:, 0]), axis=1)
    a2 = 0.5 * np.linalg.norm(np.cross(t2[:, 1] - t2[:, 0], t2[:, 2] - t2[:, 0]), axis=1)
    c = a1[:, None] * t1.mean(axis=1) + a2[:, None] * t2.mean(axis=1)
    return c / (a1 + a2)[:, None]
