"""Build ground/static/vendor/coastline_110m.json from world-atlas' land-110m.json.

Build-time only (the output is committed; nothing is fetched at run time):

    npm pack world-atlas@2.0.2 && tar xzf world-atlas-2.0.2.tgz
    python tools/build_coastline.py package/land-110m.json

land-110m.json is TopoJSON (Natural Earth 1:110m land, public domain): quantized,
delta-encoded arcs with a ``transform`` (scale, translate). Every arc of the land
object is a piece of coastline, so the output is simply the decoded arcs as
polylines ``[[lon, lat], ...]`` in degrees, rounded to 0.01 deg (1 km, below a
pixel of the console's map).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "ground" / "static" / "vendor" / "coastline_110m.json"


def decode_arcs(topo: dict) -> list[list[list[float]]]:
    """Absolute lon/lat polylines of every arc of a quantized TopoJSON topology."""
    (sx, sy), (tx, ty) = topo["transform"]["scale"], topo["transform"]["translate"]
    lines = []
    for arc in topo["arcs"]:
        x = y = 0
        pts = []
        for dx, dy in arc:
            x += dx
            y += dy
            pts.append([round(x * sx + tx, 2), round(y * sy + ty, 2)])
        lines.append(pts)
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("land_json", type=Path, help="world-atlas land-110m.json")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    lines = decode_arcs(json.loads(args.land_json.read_text()))
    doc = {"source": "Natural Earth 1:110m land via world-atlas 2.0.2 (public domain)",
           "lines": lines}
    args.out.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
    print(f"{args.out}: {len(lines)} lines, {sum(len(x) for x in lines)} points")


if __name__ == "__main__":
    main()
