#!/usr/bin/python3
"""Peer smoothing for tests/bench/fit: Open3D 0.16's (Debian's python3-open3d) Taubin, Laplacian
and simple (neighbour-average) filters at several iteration counts on the same noisy mesh. Writes
each result as OUTDIR/<name>.ply (same vertex order and faces as the input) and prints one JSON
object: {"version", "results": [{"name", "filter", "iterations", "path", "seconds"}]}."""
import json
import os
import sys
import time

try:
    import open3d as o3d
except ImportError:
    print(json.dumps({"error": "python3-open3d is not installed (apt-get install python3-open3d)"}))
    sys.exit(0)

src, outdir = sys.argv[1], sys.argv[2]
o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
mesh = o3d.io.read_triangle_mesh(src)
settings = [("taubin", n) for n in (10, 50, 100)] + \
           [("laplacian", n) for n in (1, 3, 10)] + [("simple", n) for n in (1, 3, 5)]
results = []
for kind, n in settings:
    t = time.perf_counter()
    if kind == "taubin":
        out = mesh.filter_smooth_taubin(number_of_iterations=n)
    elif kind == "laplacian":
        out = mesh.filter_smooth_laplacian(number_of_iterations=n)
    else:
        out = mesh.filter_smooth_simple(number_of_iterations=n)
    seconds = time.perf_counter() - t
    name = "open3d_%s_%d" % (kind, n)
    path = os.path.join(outdir, name + ".ply")
    o3d.io.write_triangle_mesh(path, out, write_ascii=False, compressed=False)
    results.append({"name": name, "filter": kind, "iterations": n, "path": path,
                    "seconds": seconds})
print(json.dumps({"version": o3d.__version__, "results": results}))
