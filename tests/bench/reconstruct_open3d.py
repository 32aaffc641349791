#!/usr/bin/python3
"""Peer for tests/bench/reconstruct: Open3D 0.16 (Debian's python3-open3d) RGB-D odometry with the
hybrid term, chained frame to frame, integrating into ScalableTSDFVolume at the same voxel size.

usage: reconstruct_open3d.py MANIFEST.json OUT_TRAJECTORY.txt
Prints one JSON object: seconds for the whole job and per stage; writes the trajectory (TUM)."""
import json
import sys
import time

try:
    import numpy as np
    import open3d as o3d
except ImportError:
    print(json.dumps({"error": "python3-open3d is not installed (apt-get install python3-open3d)"}))
    sys.exit(0)

t_start = time.perf_counter()
m = json.load(open(sys.argv[1]))
k = m["intrinsics"]
intr = o3d.camera.PinholeCameraIntrinsic(k["width"], k["height"], k["fx"], k["fy"], k["cx"], k["cy"])
vol = o3d.pipelines.integration.ScalableTSDFVolume(
    m["voxel_size_m"], m["truncation_m"], o3d.pipelines.integration.TSDFVolumeColorType.RGB8)
option = o3d.pipelines.odometry.OdometryOption()
option.depth_max = m["max_depth_m"]
jac = o3d.pipelines.odometry.RGBDOdometryJacobianFromHybridTerm()
pose = np.eye(4)
prev = None
odometry_s = integrate_s = 0.0
lost = 0
out = open(sys.argv[2], "w")
for f in m["frames"]:
    rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
        o3d.io.read_image(f["color"]), o3d.io.read_image(f["depth"]),
        depth_scale=m["depth_scale"], depth_trunc=m["max_depth_m"], convert_rgb_to_intensity=False)
    if prev is not None:
        t = time.perf_counter()
        ok, T_prev_cur, _ = o3d.pipelines.odometry.compute_rgbd_odometry(
            rgbd, prev, intr, np.eye(4), jac, option)
        odometry_s += time.perf_counter() - t
        if ok:
            pose = pose @ np.linalg.inv(T_prev_cur)
        else:
            lost += 1
    t = time.perf_counter()
    vol.integrate(rgbd, intr, np.linalg.inv(pose))
    integrate_s += time.perf_counter() - t
    prev = rgbd
    R = pose[:3, :3]
    # Rotation matrix to quaternion (x, y, z, w).
    w = np.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2, R[2, 1] - R[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2, R[0, 2] - R[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2, R[1, 0] - R[0, 1])
    out.write("%.6f %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n" % (f["t"], pose[0, 3], pose[1, 3], pose[2, 3], x, y, z, w))
out.close()
t = time.perf_counter()
mesh = vol.extract_triangle_mesh()
extract_s = time.perf_counter() - t
print(json.dumps({"version": o3d.__version__, "frames": len(m["frames"]), "lost": lost,
                  "total_s": time.perf_counter() - t_start, "odometry_s": odometry_s,
                  "integrate_s": integrate_s, "extract_s": extract_s,
                  "faces": len(mesh.triangles)}))
