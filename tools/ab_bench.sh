#!/usr/bin/env bash
# A/B timing on a noisy machine: runs `percept bench --filter FILTER` with
# two binaries in alternation, ROUNDS times, and prints each case's best
# time per binary and their ratio. Usage:
#   tools/ab_bench.sh OLD_BINARY NEW_BINARY FILTER [ROUNDS]
set -euo pipefail
old=$1 new=$2 filter=$3 rounds=${4:-3}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for r in $(seq "$rounds"); do
  for side in old new; do
    bin=${!side}
    "$bin" bench --filter "$filter" --json 2>/dev/null | grep '"kernel"' >> "$tmp/$side.jsonl" || true
  done
done
python3 - "$tmp" <<'PY'
import json, sys, collections
d = sys.argv[1]
best = {}
for side in ("old", "new"):
    b = collections.OrderedDict()
    for line in open(f"{d}/{side}.jsonl"):
        r = json.loads(line)
        b[r["kernel"]] = min(b.get(r["kernel"], 1e9), r["seconds"])
    best[side] = b
print(f"{'case':<52} {'old':>10} {'new':>10} {'speed-up':>9}")
for k, t_old in best["old"].items():
    t_new = best["new"].get(k)
    if t_new is None:
        continue
    print(f"{k:<52} {t_old*1e3:9.2f}ms {t_new*1e3:9.2f}ms {t_old/t_new:8.2f}x")
PY
