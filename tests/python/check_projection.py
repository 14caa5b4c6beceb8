"""Check a projected mine grid's GeoJSON pair against PROJ (tests/cli/projection.rs).

Usage: check_projection.py WGS84_FILE GRID_FILE LAT LON EAST NORTH ROTATION_DEG SCALE

Both files must be valid GeoJSON (PyPI `geojson`); the WGS84 file plain RFC 7946 (no `crs` member), the
grid file naming its grid in `grid_crs`. Every vertex of the WGS84 file is taken back to the grid
independently of haulmon: pyproj's WGS84 -> Earth-centred -> topocentric (east, north, up at the grid
point), then the grid's rotation and scale. Prints the largest distance to the grid file's vertex (m)
as JSON; the test compares it with its tolerance.
"""

import json
import math
import sys

import geojson
import pyproj


def main():
    wgs84_path, grid_path = sys.argv[1], sys.argv[2]
    lat0, lon0, east0, north0, rot, scale = map(float, sys.argv[3:9])
    texts = [open(p, encoding="utf-8").read() for p in (wgs84_path, grid_path)]
    problems = []
    for path, text in zip((wgs84_path, grid_path), texts):
        obj = geojson.loads(text)
        if not obj.is_valid:
            problems.append(f"{path}: {obj.errors()}")
    wgs84, grid = (json.loads(t) for t in texts)
    if "crs" in wgs84:
        problems.append("the WGS84 file has a crs member (RFC 7946 has none)")
    if "name" not in grid.get("grid_crs", {}):
        problems.append("the grid file does not name its grid in grid_crs")
    to_enu = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
        "+step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0!r} +lon_0={lon0!r} +h_0=0"
    )
    s, c = math.sin(math.radians(rot)), math.cos(math.radians(rot))
    worst, vertices = 0.0, 0
    if len(wgs84["features"]) != len(grid["features"]) or not wgs84["features"]:
        problems.append("the files have different (or no) features")
    for fw, fg in zip(wgs84["features"], grid["features"]):
        cw, cg = fw["geometry"]["coordinates"], fg["geometry"]["coordinates"]
        if fw["geometry"]["type"] == "Point":
            cw, cg = [cw], [cg]
        for pw, pg in zip(cw, cg):
            lon, lat = pw[0], pw[1]
            if not (-180 <= lon <= 180 and -90 <= lat <= 90):
                problems.append(f"not a longitude and latitude: {pw}")
            e, n, _ = to_enu.transform(lon, lat, 0.0)
            east = east0 + scale * (e * c - n * s)
            north = north0 + scale * (e * s + n * c)
            worst = max(worst, math.hypot(east - pg[0], north - pg[1]))
            vertices += 1
    print(json.dumps({"problems": problems, "max_error_m": worst, "vertices": vertices}))


if __name__ == "__main__":
    main()
