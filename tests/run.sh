#!/usr/bin/env bash
# The whole test suite: reports the Vulkan device and validation state, then runs CTest.
set -euo pipefail
cd "$(dirname "$0")/.."
build_dir=${BUILD_DIR:-build}
echo "== device the tests run on (FUSION_VK_VALIDATION=1) =="
FUSION_VK_VALIDATION=1 "$build_dir/fusion" info | python3 -c "
import json, sys
i = json.load(sys.stdin)
d = i['device']
print('device: %s (%s, driver %s %s, Vulkan %s); validation: %s' % (d['name'], d['type'],
      d['driver'], d['driver_info'], d['vulkan'], 'on' if i['validation'] else 'off'))
"
ctest --test-dir "$build_dir" --output-on-failure -j "${JOBS:-$(nproc)}"
