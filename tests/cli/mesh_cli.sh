#!/usr/bin/env bash
# `fusion mesh-info` and `fusion convert` end to end: formats, --json, --repair, --strict, errors.
set -u
fusion=$1
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

# A bowtie (two triangles sharing only vertex 0) with colours: non-manifold, as scans are.
cat >"$dir/bowtie.off" <<'OFF'
COFF
5 2 0
0 0 0 255 0 0 255
1 0 0 0 255 0 255
1 1 0 0 0 255 255
-1 0 0 255 255 0 255
-1 -1 0 0 255 255 255
3 0 1 2
3 0 3 4
OFF

"$fusion" mesh-info "$dir/bowtie.off" >"$dir/info.txt" || fail "mesh-info failed"
grep -q "5 vertices, 2 faces, colours" "$dir/info.txt" || fail "mesh-info text: $(cat "$dir/info.txt")"
grep -q "NOT manifold" "$dir/info.txt" || fail "mesh-info did not flag the bowtie"

"$fusion" mesh-info "$dir/bowtie.off" --json >"$dir/info.json" || fail "mesh-info --json failed"
python3 - "$dir/info.json" <<'PY' || fail "mesh-info --json content"
import json, sys
j = json.load(open(sys.argv[1]))
assert j["vertices"] == 5 and j["faces"] == 2 and j["colors"] is True, j
assert j["check"]["non_manifold_vertices"] == 1 and j["check"]["manifold"] is False, j["check"]
assert j["check"]["first"]["non_manifold_vertex"] == 0
assert abs(j["angles"]["min_deg"] - 45) < 1e-6 and abs(j["angles"]["max_deg"] - 90) < 1e-6, j["angles"]
PY

# Every format from the extension; a non-manifold mesh converts with a warning.
for ext in ply obj stl glb coff; do
  "$fusion" convert "$dir/bowtie.off" "$dir/out.$ext" 2>"$dir/err.txt" || fail "convert to $ext"
  grep -q "warning: .*non-manifold" "$dir/err.txt" || fail "no non-manifold warning for $ext"
  [[ -s "$dir/out.$ext" ]] || fail "empty $ext"
done
"$fusion" convert "$dir/out.ply" "$dir/back.off" 2>/dev/null || fail "convert back"
"$fusion" mesh-info "$dir/back.off" | grep -q "5 vertices, 2 faces, colours" || fail "round trip lost data"

# --strict refuses, --repair fixes and writes the repaired mesh.
if "$fusion" convert "$dir/bowtie.off" "$dir/strict.ply" --strict 2>"$dir/err.txt"; then
  fail "--strict accepted a non-manifold mesh"
fi
grep -q "non-manifold vertices" "$dir/err.txt" || fail "--strict message: $(cat "$dir/err.txt")"
[[ ! -e "$dir/strict.ply" ]] || fail "--strict still wrote the file"
"$fusion" convert "$dir/bowtie.off" "$dir/fixed.ply" --repair 2>"$dir/err.txt" || fail "--repair"
grep -q "vertex copies added" "$dir/err.txt" || fail "--repair did not report: $(cat "$dir/err.txt")"
"$fusion" mesh-info "$dir/fixed.ply" --json | python3 -c '
import json, sys
j = json.load(sys.stdin)
assert j["vertices"] == 6 and j["check"]["clean"] is True, j["check"]' || fail "repaired mesh is not clean"

# Bad input: clear errors, exit status 1, no crash.
printf 'ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n' >"$dir/badindex.ply"
"$fusion" mesh-info "$dir/badindex.ply" 2>"$dir/err.txt"; rc=$?
[[ $rc -eq 1 ]] || fail "bad index: exit $rc"
grep -q "face 0 refers to vertex 9" "$dir/err.txt" || fail "bad index message: $(cat "$dir/err.txt")"
: >"$dir/empty.obj"
"$fusion" mesh-info "$dir/empty.obj" 2>"$dir/err.txt"; rc=$?
[[ $rc -eq 1 ]] && grep -q "empty" "$dir/err.txt" || fail "empty file: exit $rc $(cat "$dir/err.txt")"
"$fusion" mesh-info "$dir/missing.ply" 2>"$dir/err.txt"; rc=$?
[[ $rc -eq 1 ]] && grep -q "cannot open" "$dir/err.txt" || fail "missing file: exit $rc"
"$fusion" convert "$dir/bowtie.off" "$dir/out.xyz" 2>/dev/null && fail "unknown extension accepted"

# Paths that are not mesh files are refused by name and at once: a directory, a FIFO (which
# used to block forever), a device (/dev/zero used to run out of memory).
mkdir "$dir/adir.ply"
"$fusion" mesh-info "$dir/adir.ply" 2>"$dir/err.txt"; rc=$?
[[ $rc -eq 1 ]] && grep -q "adir.ply: is a directory" "$dir/err.txt" || fail "directory: exit $rc $(cat "$dir/err.txt")"
mkfifo "$dir/pipe.obj"
timeout 10 "$fusion" mesh-info "$dir/pipe.obj" 2>"$dir/err.txt"; rc=$?
[[ $rc -eq 1 ]] && grep -q "pipe.obj: is a named pipe (FIFO)" "$dir/err.txt" || fail "fifo: exit $rc $(cat "$dir/err.txt")"
if [[ -c /dev/zero ]]; then
  timeout 10 "$fusion" convert /dev/zero "$dir/zero.ply" 2>"$dir/err.txt"; rc=$?
  [[ $rc -eq 1 ]] && grep -q "/dev/zero: is a character device" "$dir/err.txt" || fail "/dev/zero: exit $rc $(cat "$dir/err.txt")"
fi

# --repair that leaves no faces refuses instead of writing an empty mesh with exit 0.
printf 'OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 0 1\n3 1 2 2\n' >"$dir/degenerate.off"
"$fusion" convert "$dir/degenerate.off" "$dir/nothing.ply" --repair 2>"$dir/err.txt"; rc=$?
[[ $rc -eq 1 ]] && grep -q "left no faces (all 2 were" "$dir/err.txt" || fail "empty repair: exit $rc $(cat "$dir/err.txt")"
[[ ! -e "$dir/nothing.ply" ]] || fail "--repair wrote an empty mesh"

# A tristrip PLY converts with its faces (it used to read as a point cloud and write 0 faces).
printf 'ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement tristrips 1\nproperty list int int vertex_indices\nend_header\n0 0 0\n0 1 0\n1 0 0\n1 1 0\n4 0 1 2 3\n' >"$dir/strips.ply"
"$fusion" convert "$dir/strips.ply" "$dir/strips.off" 2>"$dir/err.txt" || fail "convert strips: $(cat "$dir/err.txt")"
"$fusion" mesh-info "$dir/strips.off" | grep -q "4 vertices, 2 faces" || fail "strips lost their faces"

# The Stanford bunny from shared data, when it is there.
bunny="$(dirname "$0")/../../../shared/data/meshes/stanford-bunny.obj"
if [[ -f "$bunny" ]]; then
  "$fusion" mesh-info "$bunny" --json | python3 -c '
import json, sys
j = json.load(sys.stdin)
assert j["faces"] > 1000, j["faces"]
print("bunny:", j["vertices"], "vertices,", j["faces"], "faces, manifold:", j["check"]["manifold"])' || fail "bunny"
else
  echo "skipped: no shared bunny"
fi
echo "ok: mesh CLI"
