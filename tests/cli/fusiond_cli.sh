#!/usr/bin/env bash
# fusiond's command line: --help documents every flag, bad flags and values exit 2 naming them,
# and an address already in use is a clear error (exit 1), not a hang.
set -euo pipefail
fusiond=$1
help=$("$fusiond" --help)
for flag in --listen --data --workers --http-threads --max-body-mb --read-timeout \
            --write-timeout --max-attempts --device --port-file --web --kinect-replay --config; do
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
echo "fusiond cli ok"
