"""Platform geometry data file (TOML): loader, validator and panel mesher.

The platform is a rectangular body box, a rectangular intake area on one of the box
faces and any number of flat rectangular wings (two-sided sheets, or thin boxes when
``thickness_m > 0``). The default file is ``sim_server/aero/data/platform_6u.toml``
(docs/model.md section 1). Every error names the offending key, e.g. ``wing[1].edge2_B_m``.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim_server.aero.layouts import DEFAULT_LAYOUT, LAYOUTS, geometry_path
from sim_server.aero.panels import Panels, quads_to_panels

FloatArray = NDArray[np.float64]

DEFAULT_GEOMETRY_FILE = LAYOUTS[DEFAULT_LAYOUT].geometry_file
_FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
_MAX_PANELS = 400_000


class GeometryError(ValueError):
    """The geometry file is invalid; the message starts with the offending key."""


@dataclass(frozen=True, eq=False)
class Wing:
    """One flat rectangular wing.

    Attributes:
        name: part name.
        centre_B_m: centre of the rectangle [m].
        edge1_B_m, edge2_B_m: full-length perpendicular edge vectors [m]; the
            aerodynamic normal of the front side is edge1 × edge2.
        thickness_m: 0 for a two-sided sheet, else a thin box of this thickness [m].
        cell_normal_B: unit normal of the sun-facing (cell) side [-].
    """

    name: str
    centre_B_m: FloatArray
    edge1_B_m: FloatArray
    edge2_B_m: FloatArray
    thickness_m: float
    cell_normal_B: FloatArray


@dataclass(frozen=True, eq=False)
class Geometry:
    """Validated platform geometry (body axes, metres).

    Attributes:
        name: description.
        A_ref_m2, L_ref_m: reference area A_f [m²] and length L [m] of (38)-(39).
        cog_B_m: centre of gravity offset from the geometric centre Δr_CoG [m].
        body_size_m: body box extents along x_B, y_B, z_B [m].
        body_centre_B_m: body box centre [m] (the geometric centre is the origin).
        intake_face: body face carrying the intake, one of "+x", "-x", ... "-z".
        intake_size_m: intake extents along the two other body axes, in axis order [m].
        intake_centre_B_m: centre of the intake rectangle (on the face plane) [m].
        wings: the wings.
        panel_size_m: largest panel edge of the mesh [m].
        source_text: the TOML text the geometry was read from (recorded in tables).
    """

    name: str
    A_ref_m2: float
    L_ref_m: float
    cog_B_m: FloatArray
    body_size_m: FloatArray
    body_centre_B_m: FloatArray
    intake_face: str | None
    intake_size_m: FloatArray | None
    intake_centre_B_m: FloatArray | None
    wings: tuple[Wing, ...]
    panel_size_m: float
    source_text: str = ""

    @property
    def intake_area_m2(self) -> float:
        """Intake inlet area A_itk [m²] (0 without an intake)."""
        return 0.0 if self.intake_size_m is None else float(np.prod(self.intake_size_m))


# ----------------------------------------------------------------------------- parsing


def _require(table: dict[str, Any], key: str, path: str) -> Any:
    if key not in table:
        raise GeometryError(f"{path}{key}: missing required key")
    return table[key]


def _check_keys(table: dict[str, Any], allowed: set[str], path: str) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        raise GeometryError(
            f"{path}{extra[0]}: unknown key (allowed: {', '.join(sorted(allowed))})"
        )


def _table(value: Any, path: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise GeometryError(f"{path}: expected a table, got {type(value).__name__}")
    return value


def _number(value: Any, key: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GeometryError(f"{key}: expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise GeometryError(f"{key}: must be finite, got {value!r}")
    if positive and not x > 0.0:
        raise GeometryError(f"{key}: must be positive, got {value!r}")
    if nonneg and x < 0.0:
        raise GeometryError(f"{key}: must be non-negative, got {value!r}")
    return x


def _vector(value: Any, key: str, n: int = 3, *, positive: bool = False) -> FloatArray:
    if not isinstance(value, list) or len(value) != n:
        raise GeometryError(f"{key}: expected a list of {n} numbers, got {value!r}")
    return np.array([_number(v, f"{key}[{i}]", positive=positive) for i, v in enumerate(value)])


def parse_geometry(data: dict[str, Any], source_text: str = "") -> Geometry:
    """Validate a parsed TOML document and return the :class:`Geometry`.

    Raises:
        GeometryError: naming the offending key.
    """
    _check_keys(data, {"name", "reference", "mass", "body", "intake", "wing", "mesh"}, "")
    name = data.get("name", "unnamed")
    if not isinstance(name, str):
        raise GeometryError(f"name: expected a string, got {name!r}")

    ref = _table(_require(data, "reference", ""), "reference")
    _check_keys(ref, {"area_m2", "length_m"}, "reference.")
    A_ref = _number(_require(ref, "area_m2", "reference."), "reference.area_m2", positive=True)
    L_ref = _number(_require(ref, "length_m", "reference."), "reference.length_m", positive=True)

    mass = _table(data.get("mass", {}), "mass")
    _check_keys(mass, {"cog_B_m"}, "mass.")
    cog = _vector(mass.get("cog_B_m", [0.0, 0.0, 0.0]), "mass.cog_B_m")

    body = _table(_require(data, "body", ""), "body")
    _check_keys(body, {"size_m", "centre_B_m"}, "body.")
    size = _vector(_require(body, "size_m", "body."), "body.size_m", positive=True)
    centre = _vector(body.get("centre_B_m", [0.0, 0.0, 0.0]), "body.centre_B_m")

    intake_face: str | None = None
    intake_size: FloatArray | None = None
    intake_centre: FloatArray | None = None
    if "intake" in data:
        itk = _table(data["intake"], "intake")
        _check_keys(itk, {"face", "size_m", "centre_B_m"}, "intake.")
        intake_face = _require(itk, "face", "intake.")
        if intake_face not in _FACES:
            raise GeometryError(f"intake.face: must be one of {_FACES}, got {intake_face!r}")
        intake_size = _vector(_require(itk, "size_m", "intake."), "intake.size_m", 2,
                              positive=True)
        intake_centre = _vector(_require(itk, "centre_B_m", "intake."), "intake.centre_B_m")
        axis = "xyz".index(intake_face[1])
        sign = 1.0 if intake_face[0] == "+" else -1.0
        plane = centre[axis] + sign * size[axis] / 2
        if abs(intake_centre[axis] - plane) > 1e-6:
            raise GeometryError(
                f"intake.centre_B_m: {'xyz'[axis]} = {intake_centre[axis]} is not on the "
                f"{intake_face} face plane {'xyz'[axis]} = {plane}"
            )
        others = [k for k in range(3) if k != axis]
        for i, k in enumerate(others):
            lo = intake_centre[k] - intake_size[i] / 2
            hi = intake_centre[k] + intake_size[i] / 2
            if lo < centre[k] - size[k] / 2 - 1e-9 or hi > centre[k] + size[k] / 2 + 1e-9:
                raise GeometryError(
                    f"intake.size_m: the intake extends beyond the {intake_face} face "
                    f"along {'xyz'[k]}_B"
                )

    wings_raw = data.get("wing", [])
    if not isinstance(wings_raw, list):
        raise GeometryError("wing: expected an array of tables ([[wing]])")
    wings: list[Wing] = []
    names = {"body", "intake"}
    for i, w_any in enumerate(wings_raw):
        p = f"wing[{i}]."
        w = _table(w_any, f"wing[{i}]")
        _check_keys(
            w, {"name", "centre_B_m", "edge1_B_m", "edge2_B_m", "thickness_m", "cell_normal_B"}, p
        )
        wname = w.get("name", f"wing{i}")
        if not isinstance(wname, str) or not wname:
            raise GeometryError(f"{p}name: expected a non-empty string, got {wname!r}")
        if wname in names:
            raise GeometryError(f"{p}name: duplicate part name {wname!r}")
        names.add(wname)
        wc = _vector(_require(w, "centre_B_m", p), p + "centre_B_m")
        e1 = _vector(_require(w, "edge1_B_m", p), p + "edge1_B_m")
        e2 = _vector(_require(w, "edge2_B_m", p), p + "edge2_B_m")
        for key, e in (("edge1_B_m", e1), ("edge2_B_m", e2)):
            if np.linalg.norm(e) <= 0.0:
                raise GeometryError(f"{p}{key}: must have non-zero length")
        cosang = float(np.dot(e1, e2) / (np.linalg.norm(e1) * np.linalg.norm(e2)))
        if abs(cosang) > 1e-9:
            raise GeometryError(f"{p}edge2_B_m: must be perpendicular to edge1_B_m "
                                f"(cos = {cosang:.3g})")
        th = _number(w.get("thickness_m", 0.0), p + "thickness_m", nonneg=True)
        n_front = np.cross(e1, e2)
        n_front /= np.linalg.norm(n_front)
        cn = _vector(w.get("cell_normal_B", list(n_front)), p + "cell_normal_B")
        if abs(np.linalg.norm(cn) - 1.0) > 1e-9 or abs(abs(float(cn @ n_front)) - 1.0) > 1e-9:
            raise GeometryError(
                f"{p}cell_normal_B: must be a unit vector along ±(edge1 × edge2) = "
                f"±{n_front.tolist()}"
            )
        wings.append(Wing(wname, wc, e1, e2, th, cn))

    mesh = _table(data.get("mesh", {}), "mesh")
    _check_keys(mesh, {"panel_size_m"}, "mesh.")
    panel_size = _number(mesh.get("panel_size_m", 0.02), "mesh.panel_size_m", positive=True)

    geom = Geometry(
        name=name,
        A_ref_m2=A_ref,
        L_ref_m=L_ref,
        cog_B_m=cog,
        body_size_m=size,
        body_centre_B_m=centre,
        intake_face=intake_face,
        intake_size_m=intake_size,
        intake_centre_B_m=intake_centre,
        wings=tuple(wings),
        panel_size_m=panel_size,
        source_text=source_text,
    )
    n_est = _estimate_panels(geom, panel_size)
    if n_est > _MAX_PANELS:
        raise GeometryError(
            f"mesh.panel_size_m: {panel_size} m gives about {n_est} panels "
            f"(limit {_MAX_PANELS}); use a larger panel size"
        )
    return geom


def load_geometry(path: str | Path | None = None, layout: str = DEFAULT_LAYOUT) -> Geometry:
    """Load and validate a geometry TOML file (default: the packaged file of ``layout``).

    Raises:
        GeometryError: the file is not valid TOML or a key is missing or wrong.
        FileNotFoundError: the file does not exist.
    """
    if path is None:
        packaged = geometry_path(layout)
        text = packaged.read_text(encoding="utf-8")
        where = packaged.name
    else:
        where = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise GeometryError(f"{where}: not a UTF-8 text file (byte {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GeometryError(f"{where}: not valid TOML: {exc}") from exc
    try:
        return parse_geometry(data, source_text=text)
    except GeometryError as exc:
        raise GeometryError(f"{where}: {exc}") from exc


# ----------------------------------------------------------------------------- meshing


@dataclass(frozen=True, eq=False)
class _Rect:
    """A rectangle p0 + s·a + t·b, s, t in [0, 1]; outward normal along a × b."""

    p0: FloatArray
    a: FloatArray
    b: FloatArray
    part: str


def _box_faces(c: FloatArray, E1: FloatArray, E2: FloatArray, E3: FloatArray,
               part: str) -> list[_Rect]:
    """The six faces of the box c ± E1/2 ± E2/2 ± E3/2 (E right-handed), outward.

    Order: +E1, -E1, +E2, -E2, +E3, -E3.
    """
    h1, h2, h3 = E1 / 2, E2 / 2, E3 / 2
    lo = c - h1 - h2 - h3
    return [
        _Rect(c + h1 - h2 - h3, E2, E3, part),
        _Rect(lo, E3, E2, part),
        _Rect(c - h1 + h2 - h3, E3, E1, part),
        _Rect(lo, E1, E3, part),
        _Rect(c - h1 - h2 + h3, E1, E2, part),
        _Rect(lo, E2, E1, part),
    ]


def _rect_breaks(length: float, cuts: list[float], panel: float) -> FloatArray:
    """Break points on [0, length] through all ``cuts``, no interval longer than panel."""
    knots = sorted({0.0, length, *[min(max(c, 0.0), length) for c in cuts]})
    pts: list[float] = [0.0]
    for lo, hi in itertools.pairwise(knots):
        if hi - lo <= 1e-12:
            continue
        n = max(1, math.ceil((hi - lo) / panel - 1e-9))
        pts.extend(lo + (hi - lo) * np.arange(1, n + 1) / n)
    return np.array(pts)


def _mesh_rect(r: _Rect, panel: float, s_cuts: list[float] | None = None,
               t_cuts: list[float] | None = None) -> FloatArray:
    """Split a rectangle into quads (K, 4, 3), cutting at the given fractions·length."""
    la, lb = float(np.linalg.norm(r.a)), float(np.linalg.norm(r.b))
    s = _rect_breaks(la, [c * la for c in (s_cuts or [])], panel) / la
    t = _rect_breaks(lb, [c * lb for c in (t_cuts or [])], panel) / lb
    S0, T0 = np.meshgrid(s[:-1], t[:-1], indexing="ij")
    S1, T1 = np.meshgrid(s[1:], t[1:], indexing="ij")

    def pt(S: FloatArray, T: FloatArray) -> FloatArray:
        return r.p0 + S.reshape(-1, 1) * r.a + T.reshape(-1, 1) * r.b

    return np.stack([pt(S0, T0), pt(S1, T0), pt(S1, T1), pt(S0, T1)], axis=1)


def _rect_triangles(r: _Rect) -> FloatArray:
    p0, p1, p2, p3 = r.p0, r.p0 + r.a, r.p0 + r.a + r.b, r.p0 + r.b
    return np.array([[p0, p1, p2], [p0, p2, p3]])


def _rects(geom: Geometry) -> list[_Rect]:
    c, s = geom.body_centre_B_m, geom.body_size_m
    rects = _box_faces(c, np.array([s[0], 0, 0.0]), np.array([0, s[1], 0.0]),
                       np.array([0, 0, s[2]]), "body")
    for w in geom.wings:
        if w.thickness_m == 0.0:
            p0 = w.centre_B_m - w.edge1_B_m / 2 - w.edge2_B_m / 2
            rects.append(_Rect(p0, w.edge1_B_m, w.edge2_B_m, w.name))
            rects.append(_Rect(p0, w.edge2_B_m, w.edge1_B_m, w.name))
        else:
            n = np.cross(w.edge1_B_m, w.edge2_B_m)
            E3 = n / np.linalg.norm(n) * w.thickness_m
            rects.extend(_box_faces(w.centre_B_m, w.edge1_B_m, w.edge2_B_m, E3, w.name))
    return rects


def _estimate_panels(geom: Geometry, panel: float) -> int:
    total = 0
    for r in _rects(geom):
        na = math.ceil(float(np.linalg.norm(r.a)) / panel) + 2
        nb = math.ceil(float(np.linalg.norm(r.b)) / panel) + 2
        total += na * nb
    return total


def mesh_geometry(geom: Geometry, panel_size_m: float | None = None) -> Panels:
    """Mesh the platform into flat quad panels with outward normals.

    Args:
        geom: validated geometry.
        panel_size_m: largest panel edge [m] (default ``geom.panel_size_m``); it sets
            the resolution of the self-shadowing, not the accuracy of the unshadowed
            coefficients (a flat panel is exact at any size).

    Returns:
        Panels with parts "body", "intake" (if any) and one per wing; the occluders
        are the un-subdivided face rectangles split into two triangles each.
    """
    panel = geom.panel_size_m if panel_size_m is None else float(panel_size_m)
    if not panel > 0.0:
        raise GeometryError(f"panel_size_m: must be positive, got {panel_size_m!r}")
    part_names = ["body"]
    if geom.intake_face is not None:
        part_names.append("intake")
    part_names.extend(w.name for w in geom.wings)

    quads: list[FloatArray] = []
    ids: list[NDArray[np.int64]] = []
    occ: list[FloatArray] = []
    rects = _rects(geom)
    intake_idx = _FACES.index(geom.intake_face) if geom.intake_face is not None else -1
    for k, r in enumerate(rects):
        occ.append(_rect_triangles(r))
        if k < 6 and geom.intake_face is not None:
            # Every body face is cut at the intake edges (along the axes it shares with
            # the intake), so the mesh keeps the mirror symmetries of the box.
            assert geom.intake_centre_B_m is not None and geom.intake_size_m is not None
            axis = "xyz".index(geom.intake_face[1])
            others = [j for j in range(3) if j != axis]
            half = dict(zip(others, geom.intake_size_m / 2, strict=True))
            cuts: list[list[float]] = []
            for edge in (r.a, r.b):
                j = int(np.argmax(np.abs(edge)))  # body faces have axis-aligned edges
                length = float(np.linalg.norm(edge))
                if j in half:
                    cuts.append([(geom.intake_centre_B_m[j] - half[j] - r.p0[j]) / length,
                                 (geom.intake_centre_B_m[j] + half[j] - r.p0[j]) / length])
                else:
                    cuts.append([])
            q = _mesh_rect(r, panel, cuts[0], cuts[1])
            pid = np.zeros(len(q), dtype=np.int64)
            if k == intake_idx:
                cen = q.mean(axis=1)
                inside = np.ones(len(q), dtype=bool)
                for j in others:
                    inside &= np.abs(cen[:, j] - geom.intake_centre_B_m[j]) < half[j]
                pid[inside] = part_names.index("intake")
            quads.append(q)
            ids.append(pid)
        else:
            q = _mesh_rect(r, panel)
            quads.append(q)
            ids.append(np.full(len(q), part_names.index(r.part)))
    return quads_to_panels(
        np.concatenate(quads),
        np.concatenate(ids).astype(np.int64),
        tuple(part_names),
        np.concatenate(occ),
        geom.A_ref_m2,
        geom.L_ref_m,
    )
