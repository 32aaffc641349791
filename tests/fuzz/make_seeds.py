#!/usr/bin/env python3
"""Writes the hand-made seeds of each fuzz target into corpus/<target>/ (small, valid inputs of
every dialect a parser knows, so the fuzzers start inside the formats rather than at their magic
numbers). The corpora the long runs reached are merged into the same folders (README.md).
JPEG seeds are not made here (no encoder in Python's standard library): image/jpeg_*.jpg were
written once with libjpeg-turbo's cjpeg-equivalent API and are committed as they are."""
import json
import os
import struct
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))


def put(target, name, data):
    d = os.path.join(HERE, "corpus", target)
    os.makedirs(d, exist_ok=True)
    if isinstance(data, str):
        data = data.encode()
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def png(width, height, bit_depth, color_type, rows, palette=None, trailer=b""):
    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(
            ">I", zlib.crc32(kind + body) & 0xFFFFFFFF)
    raw = b"".join(b"\0" + r for r in rows)
    out = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, bit_depth,
                                                            color_type, 0, 0, 0))
    if palette:
        out += chunk(b"PLTE", palette)
    return out + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"") + trailer


W, H = 16, 8
depth16 = png(W, H, 16, 0, [b"".join(struct.pack(">H", 500 + 10 * x + y) for x in range(W))
                             for y in range(H)])
rgb8 = png(W, H, 8, 2, [b"".join(bytes((x * 16, y * 32, 128)) for x in range(W))
                        for y in range(H)])
grey8 = png(W, H, 8, 0, [bytes(range(y, y + W)) for y in range(H)])
rgba8 = png(W, H, 8, 6, [b"".join(bytes((x, y, 3, 255)) for x in range(W)) for y in range(H)])
rgb16 = png(4, 2, 16, 2, [b"\x01\x02" * 12 for _ in range(2)])
pal = png(4, 2, 2, 3, [b"\x1b", b"\xe4"], palette=bytes(range(12)))
grey1 = png(8, 2, 1, 0, [b"\xaa", b"\x55"])

put("image", "depth16.png", depth16)
put("image", "rgb8.png", rgb8)
put("image", "grey8.png", grey8)
put("image", "rgba8.png", rgba8)
put("image", "rgb16.png", rgb16)
put("image", "palette2.png", pal)
put("image", "grey1.png", grey1)
put("image", "trailing.png", grey8 + b"junk")


def stream(frames, end=True, chunk=0):
    out = bytes([chunk]) + b"FSTR" + struct.pack("<HH", 1, 0)
    for header, depth, color in frames:
        h = json.dumps(header).encode()
        out += struct.pack("<I", len(h)) + h + struct.pack("<I", len(depth)) + depth
        out += struct.pack("<I", len(color)) + color
    return out + (struct.pack("<I", 0) if end else b"")


raw_depth = b"".join(struct.pack("<H", 700 + i) for i in range(W * H))
pose = [1, 0, 0, 0.1, 0, 1, 0, 0, 0, 0, 1, 0.5, 0, 0, 0, 1]
put("frame_stream", "raw", stream([({"depth": "raw", "timestamp": 1.5}, raw_depth, b"")]))
put("frame_stream", "png_color", stream([({"depth": "png", "color": "png", "pose": pose},
                                          depth16, rgb8)], chunk=7))
put("frame_stream", "two_frames", stream([({"depth": "raw"}, raw_depth, b""),
                                          ({"depth": "png", "color": "none", "pose": None},
                                           depth16, b"")], chunk=63))
put("frame_stream", "truncated", stream([({"depth": "raw"}, raw_depth, b"")], end=False)[:40])

scan = {"name": "desk", "intrinsics": {"width": 160, "height": 120, "fx": 131.0, "fy": 131.0,
                                       "cx": 79.5, "cy": 59.5},
        "depth_scale": 5000,
        "options": {"voxel_size_m": 0.01, "truncation_m": 0.04, "min_depth_m": 0.2,
                    "max_depth_m": 3.0, "poses": "given",
                    "enhance": {"subdivide": 1, "omega": 0.0625, "smooth": "isotropic",
                                "iterations": 2, "equalize": "global"}}}
put("spec", "scan.json", json.dumps(scan))
put("spec", "scan_minimal.json", json.dumps({"intrinsics": scan["intrinsics"],
                                             "depth_scale": 1000}))
put("spec", "scan_dense.json", json.dumps(dict(scan, options={"volume": "dense",
                                                              "volume_size_m": 1.5,
                                                              "poses": "icp"})))
put("spec", "enhance.json", json.dumps(scan["options"]["enhance"]))
put("spec", "pose.json", json.dumps(pose))
put("spec", "pose.txt", " ".join(str(v) for v in pose))
put("spec", "number.txt", "1305031102.175304")
put("spec", "int.txt", "100")
put("spec", "frame_header.json", json.dumps({"depth": "png", "color": "jpeg", "timestamp": 2}))

tri = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n" \
      "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n" \
      "element face 2\nproperty list uchar int vertex_indices\nend_header\n" \
      "0 0 0 255 0 0\n1 0 0 0 255 0\n1 1 0 0 0 255\n0 1 0 9 9 9\n3 0 1 2\n4 0 1 2 3\n"
put("mesh", "ascii.ply", tri)
verts = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 1)]
for endian, tag in (("<", "binary_little_endian"), (">", "binary_big_endian")):
    head = ("ply\nformat %s 1.0\ncomment seed\nelement vertex 4\nproperty float x\n"
            "property float y\nproperty float z\nproperty float nx\nproperty float ny\n"
            "property float nz\nproperty ushort red\nproperty ushort green\n"
            "property ushort blue\nelement face 2\nproperty list uchar uint vertex_index\n"
            "end_header\n" % tag).encode()
    body = b"".join(struct.pack(endian + "6f3H", *v, 0, 0, 1, 65535, 0, 1000) for v in verts)
    body += struct.pack(endian + "B3I", 3, 0, 1, 2) + struct.pack(endian + "B3I", 3, 0, 2, 3)
    put("mesh", tag + ".ply", head + body)
strips = ("ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty double x\n"
          "property double y\nproperty double z\nelement tristrips 1\n"
          "property list int int vertex_indices\nend_header\n").encode()
strips += b"".join(struct.pack("<3d", *v) for v in verts)
strips += struct.pack("<i6i", 6, 0, 1, 2, -1, 2, 3)
put("mesh", "tristrips.ply", strips)
put("mesh", "quad.obj", "# seed\nmtllib a.mtl\no quad\nv 0 0 0\nv 1 0 0 0.5 0.5 0.5\nv 1 1 0\n"
    "v 0 1 0\nvt 0 0\nvn 0 0 1\nusemtl m\nf 1/1/1 2/1/1 3/1/1 \\\n 4/1/1\nf -1 -2 -3\nl 1 2\n")
put("mesh", "bom.obj", "\ufeffv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
put("mesh", "cube.off", "OFF\n# comment\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n"
    "4 0 1 2 3 255 0 0\n")
put("mesh", "alpha.coff", "COFF\n3 1 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 128\n"
    "0 1 0 0 0 255 0\n3 0 1 2\n")
put("mesh", "nokeyword.off", "3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
facet = "facet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 1 0 0\n  vertex 0 1 0\n" \
        " endloop\nendfacet\n"
put("mesh", "two_solids.stl", "solid a\n" + facet + "endsolid a\nsolid b\n" + facet +
    "endsolid b\n")
put("mesh", "binary.stl", b"\0" * 80 + struct.pack("<I", 2) +
    struct.pack("<12fH", 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0) +
    struct.pack("<12fH", 0, 0, 1, 1, 0, 0, 1, 1, 0, 0, 1, 0, 0))


def packet(flag, seq, ts, payload):
    return b"RB\0" + bytes([flag, 0, seq, 0, 0]) + struct.pack("<I", ts) + payload


def records(format_byte, size_byte, packets):
    out = bytes([format_byte, size_byte])
    for stream_index, p in packets:
        out += bytes([stream_index]) + struct.pack("<H", len(p)) + p
    return out


# The small format of kinect_packets_fuzz.cpp: flag base 0x70, 1 + 5 % 32 = 6 bytes per packet,
# 11 * (1 + 5 / 32) = 11 bytes per frame: two packets, SOF (6 bytes) then EOF (5 bytes).
frame = [(2, packet(0x71, 0, 1, b"abcdef")), (2, packet(0x75, 1, 2, b"ghijk"))]
put("kinect_packets", "tiny_frames", records(0x70, 5, frame + [
    (2, packet(0x71, 2, 3, b"abcdef")), (2, packet(0x75, 3, 4, b"ghijk"))]))
put("kinect_packets", "tiny_gap", records(0x70, 5, frame + [
    (2, packet(0x71, 4, 3, b"abcdef")), (2, packet(0x75, 6, 4, b"ghijk")), (2, b"RB")]))
put("kinect_packets", "real_formats", records(0x70, 5, [
    (0, packet(0x71, 0, 9, bytes(1748))), (0, packet(0x72, 1, 9, bytes(1748))),
    (1, packet(0x81, 0, 9, bytes(1908))), (1, packet(0x85, 9, 9, bytes(12)))]))

zero_plane = bytearray(322)
struct.pack_into("<4f", zero_plane, 94, 7.5, 2.4, 120.0, 0.1042)
registration = bytearray(118)
struct.pack_into("<29i", registration, 2, *[(i * 7919) % 4096 - 2048 for i in range(29)])
meta = {"device": {"vendor_id": 1118, "product_id": 686, "bcd_device": 267, "model": "1414",
                   "serial": "SEED"},
        "calibration": {"zero_plane": zero_plane.hex(), "const_shift": "0000c800",
                        "registration": registration.hex(), "pad_info": "0000000000000000"},
        "modes": {"depth": {"format": "11bit", "width": 640, "height": 480, "fps": 30},
                  "video": {"format": "bayer", "width": 640, "height": 480, "fps": 30}},
        "software": "make_seeds.py"}


def kcap(metadata, recs):
    m = json.dumps(metadata).encode() if metadata is not None else b""
    out = b"KCAP" + struct.pack("<II", 1, len(m)) + m
    for endpoint, t, p in recs:
        out += bytes([endpoint, 0, 0, 0]) + struct.pack("<IQ", len(p), t) + p
    return out


recs = [(0x82, 1000, packet(0x71, 0, 5, bytes(range(256)) * 6 + bytes(212))),
        (0x81, 1100, packet(0x81, 0, 5, bytes(64))),
        (0x82, 2000, packet(0x72, 1, 5, bytes(48)))]
put("kcap", "calibrated.kcap", kcap(meta, recs))
put("kcap", "no_metadata.kcap", kcap(None, recs[:1]))
put("kcap", "defaults.kcap", kcap({"calibration": {}, "software": "x"}, recs[1:]))
