#!/usr/bin/env bash
# `fusion info` with no Vulkan driver visible must fail cleanly, naming the package to install.
set -u
fusion=$1
out=$(VK_DRIVER_FILES=/nonexistent/none.json VK_ICD_FILENAMES=/nonexistent/none.json "$fusion" info 2>&1)
rc=$?
echo "$out"
[[ $rc -eq 1 ]] || { echo "expected exit status 1, got $rc"; exit 1; }
grep -q "mesa-vulkan-drivers" <<<"$out" || { echo "the error does not name mesa-vulkan-drivers"; exit 1; }
echo "ok: no driver is a clear error"
