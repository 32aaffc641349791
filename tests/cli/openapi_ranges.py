#!/usr/bin/env python3
"""proto/openapi.yaml against the code: every range `fusion options` prints (the one table in
server/pipeline/option_ranges.hpp that the request specs check) must be documented, with the same
minimum, maximum, exclusiveness and type, wherever the spec names that field or parameter.
usage: openapi_ranges.py FUSION_BINARY OPENAPI_YAML"""
import json
import subprocess
import sys

import yaml


def places(node, name, path=""):
    """Every schema the spec gives for a property or parameter called `name`."""
    if isinstance(node, dict):
        props = node.get("properties")
        if isinstance(props, dict) and name in props:
            yield path + "/properties/" + name, props[name]
        if node.get("name") == name and isinstance(node.get("schema"), dict):
            yield path + "/parameter " + name, node["schema"]
        for k, v in node.items():
            yield from places(v, name, path + "/" + str(k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from places(v, name, path + "/" + str(i))


def main():
    fusion, spec_file = sys.argv[1], sys.argv[2]
    ranges = json.loads(subprocess.check_output([fusion, "options"]))["options"]
    spec = yaml.safe_load(open(spec_file))
    problems = []
    for r in ranges:
        found = list(places(spec, r["field"]))
        if not found:
            problems.append(f"{r['field']}: not in {spec_file}")
        for where, s in found:
            want_type = "integer" if r["integer"] else "number"
            if s.get("type") != want_type:
                problems.append(f"{where}: type {s.get('type')}, the code takes {want_type}")
            lo_key = "exclusiveMinimum" if r["min_exclusive"] else "minimum"
            other = "minimum" if r["min_exclusive"] else "exclusiveMinimum"
            if s.get(lo_key) != r["min"] or other in s:
                problems.append(f"{where}: lower bound {s.get('minimum', s.get('exclusiveMinimum'))}"
                                f" ({'exclusive' if 'exclusiveMinimum' in s else 'inclusive'}),"
                                f" the code: {r['min']} ({'exclusive' if r['min_exclusive'] else 'inclusive'})")
            if s.get("maximum") != r["max"]:
                problems.append(f"{where}: maximum {s.get('maximum')}, the code: {r['max']}")
    for p in problems:
        print("openapi_ranges:", p)
    print(f"openapi_ranges: {len(ranges)} ranges checked, {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
