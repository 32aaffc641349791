#!/usr/bin/python3
"""Peer timings for tests/bench/mesh_io: Open3D 0.16 (Debian's python3-open3d) reading and
writing the same binary PLY. Prints one JSON object: median seconds of each."""
import json
import statistics
import sys
import time

try:
    import open3d as o3d
except ImportError:
    print(json.dumps({"error": "python3-open3d is not installed (apt-get install python3-open3d)"}))
    sys.exit(0)

path, out, runs = sys.argv[1], sys.argv[2], int(sys.argv[3])
o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
reads, writes = [], []
mesh = None
for _ in range(runs):
    t = time.perf_counter()
    mesh = o3d.io.read_triangle_mesh(path)
    reads.append(time.perf_counter() - t)
    t = time.perf_counter()
    o3d.io.write_triangle_mesh(out, mesh, write_ascii=False, compressed=False)
    writes.append(time.perf_counter() - t)
print(json.dumps({"version": o3d.__version__, "faces": len(mesh.triangles),
                  "read_s": statistics.median(reads), "write_s": statistics.median(writes)}))
