#!/usr/bin/env bash
# `fusion info` prints JSON naming the device, with validation as requested.
set -eu
fusion=$1
out=$(FUSION_VK_VALIDATION=1 "$fusion" info)
echo "$out"
python3 - "$out" <<'PY'
import json, sys
info = json.loads(sys.argv[1])
dev = info["device"]
assert dev["name"], "no device name"
assert dev["type"] in ("discrete", "integrated", "virtual", "cpu", "other"), dev["type"]
assert dev["limits"]["max_storage_buffer_range"] > 0
assert info["validation"] is True, "validation was requested"
assert any(d["name"] == dev["name"] for d in info["devices"])
print("ok:", dev["name"], dev["type"])
PY
