#!/usr/bin/env bash
# fusiond's command line: --help documents every flag, bad flags and values exit 2 naming them,
# and an address already in use is a clear error (exit 1), not a hang.
set -euo pipefail
fusiond=$1
help=$("$fusiond" --help)
for flag in --listen --data --workers --http-threads --max-body-mb --read-timeout \
            --write-timeout --max-attempts --device --port-file --config --token-file \
            --cors-origin --max-streams --max-frame-mb --stream-batch-frames --stream-batch-ms \
            --web --kinect-replay --quarantine-unknown --store --blobs --role --lease-s \
            --max-connections-per-address --reimport-quarantine; do
  grep -q -- "$flag" <<<"$help" || { echo "--help does not mention $flag"; exit 1; }
done
set +e
out=$("$fusiond" --bogus 1 2>&1); rc=$?
set -e
[[ $rc == 2 && $out == *"unknown option '--bogus'"* ]] || { echo "bad flag: rc=$rc $out"; exit 1; }
set +e
out=$("$fusiond" --listen nowhere 2>&1); rc=$?
set -e
[[ $rc == 2 && $out == *"HOST:PORT"* ]] || { echo "bad --listen: rc=$rc $out"; exit 1; }
set +e
out=$("$fusiond" --workers 0 2>&1); rc=$?
set -e
[[ $rc == 2 && $out == *"--workers"* ]] || { echo "bad --workers: rc=$rc $out"; exit 1; }
set +e
out=$("$fusiond" --max-connections-per-address -1 2>&1); rc=$?
set -e
[[ $rc == 2 && $out == *"--max-connections-per-address"* ]] ||
  { echo "bad --max-connections-per-address: rc=$rc $out"; exit 1; }
# Bad stores and roles: a clear error naming the flag or the database, never a crash.
set +e
out=$("$fusiond" --store mysql://db/x 2>&1); rc=$?
set -e
[[ $rc == 2 && $out == *"--store"* ]] || { echo "bad --store: rc=$rc $out"; exit 1; }
set +e
out=$(FUSION_VK_DEVICE=none-such "$fusiond" --store postgresql://nobody@127.0.0.1:1/none \
      --data "/tmp/fusiond-cli-store-$$" 2>&1); rc=$?
set -e
rm -rf "/tmp/fusiond-cli-store-$$"
[[ $rc == 1 && $out == *"postgresql: cannot connect"* ]] ||
  { echo "unreachable --store: rc=$rc $out"; exit 1; }
set +e
out=$("$fusiond" --role boss 2>&1); rc=$?
set -e
[[ $rc == 2 && $out == *"--role"* ]] || { echo "bad --role: rc=$rc $out"; exit 1; }
# A port in use: hold one with python, then ask fusiond for it.
dir=$(mktemp -d)
trap 'kill $holder 2>/dev/null || true; rm -rf "$dir"' EXIT
python3 -c "
import socket, time, sys
s = socket.socket(); s.bind(('127.0.0.1', 0)); s.listen(1)
open(sys.argv[1], 'w').write(str(s.getsockname()[1])); time.sleep(30)" "$dir/port" &
holder=$!
for _ in $(seq 100); do [[ -s $dir/port ]] && break; sleep 0.05; done
set +e
out=$(FUSION_VK_DEVICE=none-such "$fusiond" --listen 127.0.0.1:$(cat "$dir/port") --data "$dir/data" 2>&1); rc=$?
set -e
[[ $rc == 1 && $out == *"cannot listen"* ]] || { echo "port in use: rc=$rc $out"; exit 1; }
# Token files are checked at start; so is a stream cap that would leave no thread for polls.
echo "admin x" >"$dir/bad-tokens"
set +e
out=$("$fusiond" --token-file "$dir/bad-tokens" 2>&1); rc=$?
set -e
[[ $rc == 2 && $out == *"bad-tokens:1"* ]] || { echo "bad token file: rc=$rc $out"; exit 1; }
set +e
out=$("$fusiond" --max-streams 8 --http-threads 8 2>&1); rc=$?
set -e
[[ $rc == 2 && $out == *"--max-streams"* ]] || { echo "stream cap: rc=$rc $out"; exit 1; }
# --reimport-quarantine is an action: it reports and exits, serving nothing (no GPU needed).
set +e
out=$(FUSION_VK_DEVICE=none-such "$fusiond" --data "$dir/reimport" --reimport-quarantine 2>&1); rc=$?
set -e
[[ $rc == 0 && $out == *"0 frames re-imported, 0 files left"* && $out != *"listening"* ]] ||
  { echo "--reimport-quarantine: rc=$rc $out"; exit 1; }
# Bound beyond loopback without tokens: a loud warning; with tokens: none, and 401 without one.
serve() {  # serve NAME ARGS...: start fusiond, wait for its port
  local name=$1; shift
  FUSION_VK_DEVICE=none-such "$fusiond" --data "$dir/$name" --port-file "$dir/$name.port" "$@" \
    2>"$dir/$name.log" &
  eval "${name}_pid=$!"
  for _ in $(seq 200); do [[ -s $dir/$name.port ]] && break; sleep 0.05; done
  [[ -s $dir/$name.port ]] || { echo "$name did not start: $(cat "$dir/$name.log")"; exit 1; }
}
trap 'kill $holder ${open_pid:-} ${auth_pid:-} 2>/dev/null || true; rm -rf "$dir"' EXIT
serve open --listen 0.0.0.0:0
grep -q "WARNING: listening on 0.0.0.0 WITHOUT AUTHENTICATION" "$dir/open.log" ||
  { echo "no warning: $(cat "$dir/open.log")"; exit 1; }
kill "$open_pid"; wait "$open_pid" || true
printf '# tokens\nwrite %s\nread %s\n' write-token-0123456789 read-token-0123456789 >"$dir/tokens"
serve auth --listen 0.0.0.0:0 --token-file "$dir/tokens"
! grep -q WARNING "$dir/auth.log" || { echo "warning with tokens: $(cat "$dir/auth.log")"; exit 1; }
python3 - "$(cat "$dir/auth.port")" <<'PY'
import json, sys, urllib.request, urllib.error
base = "http://127.0.0.1:" + sys.argv[1]
def status(path, token=None, method="GET", body=None):
    req = urllib.request.Request(base + path, method=method, data=body)
    if token: req.add_header("Authorization", "Bearer " + token)
    if body is not None: req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req) as r: return r.status
    except urllib.error.HTTPError as e:
        assert "error" in json.loads(e.read()), path
        return e.code
assert status("/healthz") == 200
assert status("/v1/scans") == 401
assert status("/v1/scans", "read-token-0123456789") == 200
assert status("/v1/scans", "read-token-0123456789", "POST", b"{}") == 403
assert status("/v1/scans", "write-token-0123456789", "POST", b"{}") == 400  # allowed, bad body
PY
kill "$auth_pid"; wait "$auth_pid" || true
echo "fusiond cli ok"
