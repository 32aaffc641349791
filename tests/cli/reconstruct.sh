#!/usr/bin/env bash
# `fusion reconstruct --poses given` end to end on the shared TUM sample (skipped without it),
# and its errors.
set -u
fusion=$1
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

"$fusion" reconstruct "$dir/nowhere" -o "$dir/out" 2>"$dir/err.txt" && fail "a missing dataset was accepted"
grep -q "nowhere" "$dir/err.txt" || fail "the error does not name the folder: $(cat "$dir/err.txt")"
"$fusion" reconstruct "$dir" -o "$dir/out" --voxel-size abc 2>"$dir/err.txt" && fail "bad number accepted"
grep -q "voxel-size" "$dir/err.txt" || fail "bad number message: $(cat "$dir/err.txt")"
"$fusion" reconstruct 2>/dev/null; [[ $? -eq 2 ]] || fail "no arguments should be a usage error"

tum="$(dirname "$0")/../../../shared/data/tum_fr1_xyz_37"
if [[ ! -d "$tum" ]]; then
  echo "skipped: no shared TUM sample"
  exit 0
fi
"$fusion" reconstruct "$tum" -o "$dir/out" --poses bogus 2>"$dir/err.txt" && fail "--poses bogus accepted"
grep -q "'icp' or 'given'" "$dir/err.txt" || fail "--poses message: $(cat "$dir/err.txt")"
"$fusion" reconstruct "$tum" -o "$dir/out" --volume sparse 2>"$dir/err.txt" && fail "--volume sparse accepted"
grep -q "'sparse' is not hashed or dense" "$dir/err.txt" || fail "--volume message: $(cat "$dir/err.txt")"
# The default: the hashed volume, no size given.
FUSION_VK_VALIDATION=1 "$fusion" reconstruct "$tum" -o "$dir/out" --poses given --max-frames 4 \
  --voxel-size 0.03 >"$dir/log.txt" 2>&1 || fail "reconstruct: $(cat "$dir/log.txt")"
grep -q "reconstruct: frame 4/4" "$dir/log.txt" || fail "no progress lines: $(cat "$dir/log.txt")"
for f in mesh.ply preview-normals.png preview-color.png stats.json; do
  [[ -s "$dir/out/$f" ]] || fail "missing $f"
done
head -c 8 "$dir/out/preview-color.png" | od -An -tx1 | grep -q "89 50 4e 47" || fail "preview is not a PNG"
python3 - "$dir/out/stats.json" <<'PY' || fail "stats.json"
import json, sys
s = json.load(open(sys.argv[1]))
assert s["frames"]["integrated"] == 4, s["frames"]
assert s["mesh"]["faces"] > 1000, s["mesh"]["faces"]
assert s["mesh"]["colors"] is True
assert s["mesh"]["check"]["manifold"] is True, s["mesh"]["check"]["problems"]
v = s["volume"]
assert v["kind"] == "hashed", v
assert v["blocks_allocated"] > 100 and v["blocks_resident"] == v["blocks_allocated"], v
assert v["blocks_swapped"] == 0 and v["peak_device_bytes"] >= v["blocks_allocated"] * 4096, v
assert s["ms"]["integrate_gpu"] > 0 and s["ms"]["allocate_gpu"] > 0
print("ok:", s["mesh"]["vertices"], "vertices,", s["mesh"]["faces"], "faces")
PY
# The dense grid of --volume-size, and the hashed volume bounded by the same cube: the same
# surface (unbounded, the hashed volume also keeps what lies outside the cube).
FUSION_VK_VALIDATION=1 "$fusion" reconstruct "$tum" -o "$dir/dense" --poses given --max-frames 4 \
  --voxel-size 0.03 --volume dense --volume-size 3 >"$dir/log.txt" 2>&1 || fail "dense: $(cat "$dir/log.txt")"
"$fusion" reconstruct "$tum" -o "$dir/bounded" --poses given --max-frames 4 \
  --voxel-size 0.03 --volume-size 3 >"$dir/log.txt" 2>&1 || fail "bounded: $(cat "$dir/log.txt")"
python3 - "$dir/dense/stats.json" "$dir/bounded/stats.json" "$dir/out/stats.json" <<'PY' || fail "dense stats.json"
import json, sys
d, b, h = (json.load(open(p)) for p in sys.argv[1:4])
assert d["volume"]["kind"] == "dense" and d["volume"]["resolution"] == [100, 100, 100], d["volume"]
assert d["volume"]["memory_bytes"] >= 8 * 100 ** 3
assert abs(d["mesh"]["faces"] - b["mesh"]["faces"]) < 0.03 * d["mesh"]["faces"], (d["mesh"], b["mesh"])
assert h["mesh"]["faces"] >= b["mesh"]["faces"], (h["mesh"], b["mesh"])
assert b["volume"]["memory_bytes"] < d["volume"]["memory_bytes"] / 4, (b["volume"], d["volume"])
PY
"$fusion" reconstruct "$tum" -o "$dir/tiny" --poses given --max-frames 4 --voxel-size 0.03 \
  --max-gpu-memory-mb 1 --max-host-memory-mb 0 >"$dir/log.txt" 2>&1 && fail "a 1 MiB budget without host memory fused"
grep -q -- "--max-gpu-memory-mb\|--max-host-memory-mb" "$dir/log.txt" || fail "budget message: $(cat "$dir/log.txt")"
"$fusion" mesh-info "$dir/out/mesh.ply" | grep -q "colours" || fail "mesh.ply has no colours"

# Tracking: ICP from the first camera, trajectory.txt, ATE against the ground truth.
FUSION_VK_VALIDATION=1 "$fusion" reconstruct "$tum" -o "$dir/icp" --max-frames 6 --voxel-size 0.03 \
  --intrinsics 517.3,516.5,318.6,255.3 >"$dir/log.txt" 2>&1 || fail "icp: $(cat "$dir/log.txt")"
[[ $(grep -vc '^#' "$dir/icp/trajectory.txt") -eq 6 ]] || fail "trajectory.txt: $(cat "$dir/icp/trajectory.txt")"
python3 - "$dir/icp/stats.json" <<'PY' || fail "icp stats.json"
import json, sys
s = json.load(open(sys.argv[1]))
assert s["poses"] == "icp" and s["frames"]["lost"] == 0, s["frames"]
ate = s["tracking"]["ate_vs_ground_truth"]
assert ate["matched"] == 6 and ate["rmse_m"] < 0.02, ate
print("ok: icp ATE", ate["rmse_m"])
PY
"$fusion" ate "$dir/icp/trajectory.txt" "$tum/groundtruth.txt" >"$dir/ate.json" || fail "fusion ate"
python3 -c "import json,sys; j=json.load(open(sys.argv[1])); assert j['matched'] == 6, j" "$dir/ate.json" || fail "ate output"
"$fusion" ate "$dir/icp/trajectory.txt" "$dir/missing.txt" 2>/dev/null && fail "ate of a missing file"

# --enhance: the thesis's chain on the fused mesh (here anisotropic fitting instead), in stats.json.
"$fusion" reconstruct "$tum" -o "$dir/enh" --poses given --max-frames 2 --voxel-size 0.04 \
  --volume-size 3 --enhance --smooth anisotropic --iterations 2 >"$dir/log.txt" 2>&1 ||
  fail "reconstruct --enhance: $(cat "$dir/log.txt")"
python3 - "$dir/enh/stats.json" <<'PY' || fail "--enhance stats.json"
import json, sys
s = json.load(open(sys.argv[1]))
e = s["enhance"]
assert [st["stage"] for st in e["stages"]] == ["subdivide", "smooth", "equalize"], e["stages"]
assert e["stages"][1]["mode"] == "anisotropic", e["stages"][1]
assert e["after"]["faces"] > 3.9 * e["before"]["faces"], (e["before"], e["after"])  # repair may drop a few
PY
"$fusion" reconstruct "$tum" -o "$dir/bad" --smooth sideways 2>"$dir/err.txt" && fail "bad --smooth accepted"
grep -q "none, isotropic or anisotropic" "$dir/err.txt" || fail "--smooth message: $(cat "$dir/err.txt")"
[[ ! -e "$dir/bad" ]] || fail "a refused reconstruction wrote output"
echo "ok: reconstruct"
