#!/usr/bin/env bash
# The Kinect commands on a synthetic capture: kinect-replay (mm and --raw), reconstruct FILE.kcap,
# corrupt captures, and capture without a device.
set -u
fusion=$1
synth=$2
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

"$synth" "$dir/room.kcap" --frames 3 >/dev/null || fail "kinect_synth"

"$fusion" kinect-replay "$dir/room.kcap" -o "$dir/out" 2>"$dir/err.txt" || fail "kinect-replay: $(cat "$dir/err.txt")"
for f in frame-000000.depth.png frame-000002.depth.png frame-000002.color.png camera-intrinsics.txt kinect-replay.json; do
  [[ -s "$dir/out/$f" ]] || fail "missing $f"
done
[[ ! -e "$dir/out/frame-000003.depth.png" ]] || fail "more frames than captured"
python3 - "$dir/out" <<'PY' || fail "replay output"
import json, struct, sys, zlib
d = sys.argv[1]
r = json.load(open(d + "/kinect-replay.json"))
assert r["frames"] == 3 and r["with_color"] == 3, r
assert r["streams"]["depth"]["frames"] == 3 and r["streams"]["depth"]["dropped_frames"] == 0, r
k = [line.split() for line in open(d + "/camera-intrinsics.txt")]
assert abs(float(k[0][0]) - 570.34) < 0.01 and float(k[0][2]) == 320, k
def png16(path):  # the centre pixel of a 16-bit grey PNG (all five filter types)
    data = open(path, "rb").read()
    pos, idat, w, h = 8, b"", 0, 0
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h, depth, ctype = struct.unpack(">IIBB", body[:10])
            assert depth == 16 and ctype == 0
        if kind == b"IDAT": idat += body
        pos += 12 + n
    raw, bpp, stride = zlib.decompress(idat), 2, 2 * w
    prev = bytearray(stride)
    for y in range(h):
        f, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b, c = prev[i], prev[i - bpp] if i >= bpp else 0
            if f == 1: line[i] = (line[i] + a) & 255
            elif f == 2: line[i] = (line[i] + b) & 255
            elif f == 3: line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        if y == 240: return w, h, struct.unpack(">H", bytes(line[640:642]))[0]
        prev = line
w, h, v = png16(d + "/frame-000000.depth.png")
assert (w, h) == (640, 480)
assert 700 < v < 1500, v   # mm: the room corner is 0.75-1.45 m away
print("ok: centre depth", v, "mm")
PY

"$fusion" kinect-replay "$dir/room.kcap" -o "$dir/raw" --raw 2>/dev/null || fail "kinect-replay --raw"
python3 - "$dir/raw/kinect-replay.json" <<'PY' || fail "--raw report"
import json, sys
r = json.load(open(sys.argv[1]))
assert r["depth"].startswith("raw 11-bit") and r["registered"] is False, r
PY
cmp -s "$dir/out/frame-000001.depth.png" "$dir/raw/frame-000001.depth.png" && fail "--raw wrote mm"

# The replayed folder is a 7-Scenes dataset; the capture itself reconstructs directly.
FUSION_VK_VALIDATION=1 "$fusion" reconstruct "$dir/room.kcap" -o "$dir/mesh" --voxel-size 0.03 \
  --volume-size 1.6 >"$dir/log.txt" 2>&1 || fail "reconstruct FILE.kcap: $(cat "$dir/log.txt")"
python3 - "$dir/mesh/stats.json" <<'PY' || fail "reconstruct stats"
import json, sys
s = json.load(open(sys.argv[1]))
assert s["frames"]["integrated"] == 3 and s["frames"]["lost"] == 0, s["frames"]
assert s["mesh"]["faces"] > 1000 and s["mesh"]["colors"] is True, s["mesh"]
print("ok: reconstructed", s["mesh"]["faces"], "faces")
PY

# Corrupt captures: the error names the record.
head -c 200000 "$dir/room.kcap" >"$dir/cut.kcap"
"$fusion" kinect-replay "$dir/cut.kcap" -o "$dir/cut" 2>"$dir/err.txt" && fail "a truncated capture was accepted"
grep -q "cut.kcap: record [0-9]* (byte [0-9]*): truncated" "$dir/err.txt" || fail "truncation message: $(cat "$dir/err.txt")"
printf 'KCAX' >"$dir/bad.kcap"
"$fusion" reconstruct "$dir/bad.kcap" -o "$dir/bad" 2>"$dir/err.txt" && fail "a bad capture was accepted"
grep -q 'does not start with "KCAP"' "$dir/err.txt" || fail "magic message: $(cat "$dir/err.txt")"
"$fusion" kinect-replay 2>/dev/null; [[ $? -eq 2 ]] || fail "no arguments should be a usage error"

# Live capture needs a device; without one it fails cleanly and writes nothing.
kinect_present=0
for d in /sys/bus/usb/devices/*; do
  [[ -r "$d/idVendor" ]] || continue
  if [[ $(cat "$d/idVendor") == 045e && ( $(cat "$d/idProduct") == 02ae || $(cat "$d/idProduct") == 02bf ) ]]; then
    kinect_present=1
  fi
done
if [[ $kinect_present -eq 0 ]]; then
  "$fusion" capture -o "$dir/live.kcap" --seconds 1 2>"$dir/err.txt" && fail "capture without a Kinect succeeded"
  grep -q "no Kinect found" "$dir/err.txt" || fail "capture message: $(cat "$dir/err.txt")"
  [[ ! -e "$dir/live.kcap" ]] || fail "capture without a device left a file"
fi
"$fusion" capture --seconds 0 -o "$dir/x.kcap" 2>"$dir/err.txt" && fail "--seconds 0 accepted"
grep -q "seconds" "$dir/err.txt" || fail "--seconds message"
echo "ok: kinect cli"
