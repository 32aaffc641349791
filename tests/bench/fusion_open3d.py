#!/usr/bin/python3
"""Peer timings for tests/bench/fusion: Open3D 0.16 (Debian's python3-open3d) integrating the same
frames at the same poses and voxel size into UniformTSDFVolume and ScalableTSDFVolume.

usage: fusion_open3d.py MANIFEST.json
The manifest (written by bench_fusion) lists the intrinsics, the volume and per frame the depth
PNG, the colour PNG and T_world_camera (row-major). Prints one JSON object."""
import json
import statistics
import sys
import time

try:
    import numpy as np
    import open3d as o3d
except ImportError:
    print(json.dumps({"error": "python3-open3d is not installed (apt-get install python3-open3d)"}))
    sys.exit(0)

m = json.load(open(sys.argv[1]))
k = m["intrinsics"]
intr = o3d.camera.PinholeCameraIntrinsic(k["width"], k["height"], k["fx"], k["fy"], k["cx"], k["cy"])
vol = m["volume"]
color = o3d.pipelines.integration.TSDFVolumeColorType.RGB8

frames = []
for f in m["frames"]:
    depth = o3d.io.read_image(f["depth"])
    rgb = o3d.io.read_image(f["color"])
    rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
        rgb, depth, depth_scale=m["depth_scale"], depth_trunc=m["max_depth_m"],
        convert_rgb_to_intensity=False)
    T = np.array(f["T_world_camera"], dtype=np.float64).reshape(4, 4)
    frames.append((rgbd, np.linalg.inv(T)))


def run(volume):
    per_frame = []
    for rgbd, extrinsic in frames:
        t = time.perf_counter()
        volume.integrate(rgbd, intr, extrinsic)
        per_frame.append(time.perf_counter() - t)
    t = time.perf_counter()
    mesh = volume.extract_triangle_mesh()
    extract = time.perf_counter() - t
    return {"integrate_median_ms": 1000 * statistics.median(per_frame),
            "integrate_total_ms": 1000 * sum(per_frame),
            "extract_ms": 1000 * extract,
            "vertices": len(mesh.vertices), "faces": len(mesh.triangles)}


uniform = o3d.pipelines.integration.UniformTSDFVolume(
    vol["size_m"], vol["resolution"], vol["truncation_m"], color,
    np.array(vol["origin_m"], dtype=np.float64).reshape(3, 1))
scalable = o3d.pipelines.integration.ScalableTSDFVolume(
    vol["voxel_size_m"], vol["truncation_m"], color)
print(json.dumps({"version": o3d.__version__, "frames": len(frames),
                  "uniform": run(uniform), "scalable": run(scalable)}))
