#!/usr/bin/env bash
# `fusion enhance` end to end: subdivision counts, equalization, plots, JSON, repair, errors.
set -u
fusion=$1
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

# An octahedron (closed, 6 vertices, 12 edges, 8 faces) with dim, low-contrast colours.
cat >"$dir/octa.off" <<'OFF'
COFF
6 8 0
1 0 0 100 90 80 255
-1 0 0 110 100 90 255
0 1 0 120 110 100 255
0 -1 0 105 95 85 255
0 0 1 115 105 95 255
0 0 -1 125 115 105 255
3 0 2 4
3 2 1 4
3 1 3 4
3 3 0 4
3 2 0 5
3 1 2 5
3 3 1 5
3 0 3 5
OFF

"$fusion" enhance "$dir/octa.off" -o "$dir/out.ply" --subdivide 2 --equalize global \
  --plots "$dir/plots" >"$dir/out.txt" || fail "enhance failed: $(cat "$dir/out.txt")"
grep -q "before: 6 vertices, 8 faces, manifold, closed" "$dir/out.txt" || fail "before line: $(cat "$dir/out.txt")"
# V' = V + E per level: 6 -> 18 -> 66 vertices; F' = 4F: 8 -> 128 faces.
grep -q "subdivide: 2 butterfly iterations (omega 0.0625): 6 -> 66 vertices, 8 -> 128 faces" \
  "$dir/out.txt" || fail "subdivide line: $(cat "$dir/out.txt")"
grep -q "equalize: global (count-weighted)" "$dir/out.txt" || fail "equalize line"
grep -q "after: 66 vertices, 128 faces, manifold, closed" "$dir/out.txt" || fail "after line"
for f in intensity-before.svg intensity-after.svg intensity.svg; do
  python3 -c "import xml.dom.minidom,sys; xml.dom.minidom.parse(sys.argv[1])" "$dir/plots/$f" ||
    fail "$f is not well-formed SVG"
done
"$fusion" mesh-info "$dir/out.ply" --json >"$dir/info.json" || fail "mesh-info of the result"
python3 - "$dir/info.json" <<'PY' || fail "result content"
import json, sys
j = json.load(open(sys.argv[1]))
assert j["vertices"] == 66 and j["faces"] == 128 and j["colors"], j
assert j["check"]["manifold"] and j["check"]["closed"], j["check"]
PY

# The whole chain in the thesis's order, fitting on the GPU (lavapipe here) and on the CPU.
for device in gpu cpu; do
  "$fusion" enhance "$dir/octa.off" -o "$dir/chain-$device.ply" --subdivide 2 --smooth isotropic \
    --iterations 3 --fit-device $device --equalize global --json >"$dir/chain.json" ||
    fail "chain on $device"
  python3 - "$dir/chain.json" "$device" <<'PY' || fail "chain stats on $device: $(cat "$dir/chain.json")"
import json, sys
j = json.load(open(sys.argv[1]))
st = j["stages"]
assert [s["stage"] for s in st] == ["subdivide", "smooth", "equalize"], st
sm = st[1]
assert sm["mode"] == "isotropic" and 1 <= sm["iterations"] <= 3, sm
assert (sm["device"] == "cpu") == (sys.argv[2] == "cpu"), sm
assert j["after"]["vertices"] == 66 and j["after"]["manifold"], j["after"]
PY
done

# --json: the stages and the spread of intensities after equalization.
"$fusion" enhance "$dir/octa.off" -o "$dir/eq.off" --equalize adaptive --regions 4 \
  --clip-limit 300 --json >"$dir/stats.json" || fail "enhance --json"
python3 - "$dir/stats.json" <<'PY' || fail "--json content: $(cat "$dir/stats.json")"
import json, sys
j = json.load(open(sys.argv[1]))
st = j["stages"]
assert len(st) == 1 and st[0]["stage"] == "equalize" and st[0]["mode"] == "adaptive", st
assert st[0]["regions"] == 4, st
b, a = j["before"]["intensity"], j["after"]["intensity"]
assert a["std"] > 3 * b["std"], (b, a)   # 6 vertices spread over the range
assert a["max"] > 0.85, a   # the brightest, reddish, is scaled back into gamut
PY

# An open, noisy 8x8 grid: by default its boundary vertices move (along their normal);
# --fix-boundary keeps them exactly.
python3 - "$dir/open.off" <<'PY'
import random, sys
random.seed(3)
n = 8
with open(sys.argv[1], "w") as f:
    f.write("OFF\n%d %d 0\n" % (n * n, 2 * (n - 1) ** 2))
    for j in range(n):
        for i in range(n):
            f.write("%g %g %g\n" % (i, j, random.gauss(0, 0.2)))
    for j in range(n - 1):
        for i in range(n - 1):
            v = j * n + i
            f.write("3 %d %d %d\n3 %d %d %d\n" % (v, v + 1, v + n + 1, v, v + n + 1, v + n))
PY
for pin in "" "--fix-boundary"; do
  "$fusion" enhance "$dir/open.off" -o "$dir/open-out$pin.off" --smooth isotropic --iterations 3 \
    --fit-device cpu $pin --json >"$dir/open.json" || fail "open grid $pin"
  python3 - "$dir/open.off" "$dir/open-out$pin.off" "$dir/open.json" "$pin" <<'PY' ||
import json, sys
def verts(path):
    lines = open(path).read().split("\n")
    nv = int(lines[1].split()[0])
    return [tuple(map(float, l.split()[:3])) for l in lines[2:2 + nv]]
a, b = verts(sys.argv[1]), verts(sys.argv[2])
n = 8
edge = [j * n + i for j in range(n) for i in range(n) if i in (0, n - 1) or j in (0, n - 1)]
moved = sum(1 for v in edge if max(abs(x - y) for x, y in zip(a[v], b[v])) > 1e-4)
sm = json.load(open(sys.argv[3]))["stages"][0]
assert sm["fix_boundary"] == (sys.argv[4] != ""), sm
if sys.argv[4]:
    assert moved == 0, "%d boundary vertices moved with --fix-boundary" % moved
else:
    assert moved > len(edge) // 2, "only %d of %d boundary vertices moved" % (moved, len(edge))
PY
    fail "boundary behaviour $pin: $(cat "$dir/open.json")"
done

# A non-manifold mesh is repaired for subdivision (or refused with --strict).
cat >"$dir/bowtie.off" <<'MESH'
OFF
5 2 0
0 0 0
1 0 0
1 1 0
-1 0 0
-1 -1 0
3 0 1 2
3 0 3 4
MESH
"$fusion" enhance "$dir/bowtie.off" -o "$dir/b.ply" --subdivide 1 >"$dir/b.txt" ||
  fail "bowtie subdivision: $(cat "$dir/b.txt")"
grep -q "repair: " "$dir/b.txt" || fail "no repair line: $(cat "$dir/b.txt")"
grep -q "after: 12 vertices, 8 faces" "$dir/b.txt" || fail "bowtie result: $(cat "$dir/b.txt")"
if "$fusion" enhance "$dir/bowtie.off" -o "$dir/s.ply" --subdivide 1 --strict 2>"$dir/err.txt"; then
  fail "--strict accepted a non-manifold mesh"
fi
grep -q "non-manifold" "$dir/err.txt" || fail "--strict message: $(cat "$dir/err.txt")"

# Bad requests fail with a message naming the problem, and write nothing.
expect_error() {
  local pattern=$1
  shift
  if "$fusion" enhance "$@" >"$dir/o.txt" 2>"$dir/e.txt"; then fail "accepted: $*"; fi
  grep -q -- "$pattern" "$dir/e.txt" || fail "message for '$*': $(cat "$dir/e.txt")"
}
expect_error "no vertex colours" "$dir/bowtie.off" -o "$dir/x.ply" --equalize global
expect_error "omega" "$dir/octa.off" -o "$dir/x.ply" --subdivide 1 --omega 0.5
expect_error "--subdivide: 'two' is not an integer" "$dir/octa.off" -o "$dir/x.ply" --subdivide two
expect_error "none, global or adaptive" "$dir/octa.off" -o "$dir/x.ply" --equalize local
expect_error "clip limit" "$dir/octa.off" -o "$dir/x.ply" --equalize adaptive --clip-limit 1
expect_error "none, isotropic or anisotropic" "$dir/octa.off" -o "$dir/x.ply" --smooth taubin
expect_error "iterations" "$dir/octa.off" -o "$dir/x.ply" --smooth isotropic --iterations 0
expect_error "auto, gpu or cpu" "$dir/octa.off" -o "$dir/x.ply" --smooth isotropic --fit-device tpu
expect_error "unknown output extension" "$dir/octa.off" -o "$dir/x.xyz"
expect_error "unknown option" "$dir/octa.off" -o "$dir/x.ply" --smoothe
printf 'COFF\n6 8 0\n1 0 0\n' >"$dir/truncated.off"
expect_error "truncated.off" "$dir/truncated.off" -o "$dir/x.ply"
[[ ! -e "$dir/x.ply" ]] || fail "a failed run wrote output"
echo "enhance CLI: ok"
