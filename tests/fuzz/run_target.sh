#!/usr/bin/env bash
# run_target.sh FUZZER SEED_DIR SECONDS: fuzzes for SECONDS (at most 500000 runs) from the seeds,
# which stay untouched (new inputs go to a scratch corpus). Fails on any crash, sanitizer report,
# leak, timeout (10 s per input) or out-of-memory (2 GB); the input that did it is kept in
# <fuzzer's folder>/artifacts/<target>/ and named in the output, for a regression test.
set -euo pipefail
fuzzer=$1 seeds=$2 seconds=$3
name=$(basename "$fuzzer")
artifacts=$(dirname "$fuzzer")/artifacts/$name
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
mkdir -p "$artifacts"
if ! "$fuzzer" -max_total_time="$seconds" -runs=500000 -timeout=10 -rss_limit_mb=2048 \
    -print_final_stats=1 -artifact_prefix="$artifacts/" "$scratch" "$seeds" 2>&1 | tail -40; then
  echo "$name: FAILED; the input is under $artifacts/" >&2
  exit 1
fi
