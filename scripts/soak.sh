#!/usr/bin/env bash
# Runs the three daemon processes on a simulated stream for a while and samples each
# process's resident memory, to show that nothing grows without bound.
#
#   scripts/soak.sh [SECONDS=600] [RATE=10] [INPUT=sim:walking_xyz] [BACKEND OPTIONS...]
#
# (e.g. `scripts/soak.sh 600 10 sim:walking_xyz --map-max-voxels 40000`)
#
# Prints one line per sample (seconds, RSS of capture / infer / backend in MiB), a JSON
# summary (after the first minute: first and last sample, means of the first and last
# minute, growth per minute fitted to every sample) and, last, the backend's report
# (frames, keyframes, map size, mapping thread) and its memory samples (resident, the
# allocator's in-use and free bytes).
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-600}
rate=${2:-10}
input=${3:-sim:walking_xyz}
shift $(($# < 3 ? $# : 3))
bin=./target/release/rvipe
[ -x "$bin" ] || { echo "soak: build first (cargo build --release -p rvipe)" >&2; exit 1; }
prefix="rvipe-soak-$$"
# SOAK_OUT=DIR keeps the backend's outputs there (trajectory, groundtruth, report).
out=${SOAK_OUT:-$(mktemp -d)}
mkdir -p "$out"
keep=${SOAK_OUT:+1}
cap='' inf='' back=''
trap 'kill -TERM $cap $inf $back 2>/dev/null || true; wait 2>/dev/null || true; report; [ -n "$keep" ] || rm -rf "$out"' EXIT
# What the backend says at the end: frames, keyframes, map size, its mapping thread.
report() {
    [ -f "$out/report.json" ] && python3 -c '
import json, sys
r = json.load(open(sys.argv[1]))
print(json.dumps({k: r.get(k) for k in ["frames", "keyframes", "dropped_frames", "latency", "map", "mapping_thread"]}))
m = r.get("memory") or {}
# The backend samples: resident memory next to the allocator in-use and free bytes.
print("backend memory (MiB):", " ".join(m.get("columns", [])))
for row in m.get("samples", []):
    print(" ".join("-" if v is None else str(v) for v in row))
' "$out/report.json" || true
}
"$bin" backend --prefix "$prefix" --input "$input" --out "$out" "$@" 2>/dev/null &
back=$!
"$bin" infer --prefix "$prefix" --features descriptor 2>/dev/null &
inf=$!
sleep 2
"$bin" capture --prefix "$prefix" --input "$input" --rate "$rate" 2>/dev/null &
cap=$!
rss() { awk '/^VmRSS/ { printf "%.1f", $2 / 1024 }' "/proc/$1/status" 2>/dev/null || echo nan; }
samples=()
for ((t = 10; t <= secs; t += 10)); do
    sleep 10
    line="$t $(rss $cap) $(rss $inf) $(rss $back)"
    echo "$line"
    samples+=("$line")
done
printf '%s\n' "${samples[@]}" | python3 -c '
import json, sys
rows = [list(map(float, l.split())) for l in sys.stdin if l.strip()]
warm = [r for r in rows if r[0] >= 60] or rows
first, last = warm[0], warm[-1]
names = ["capture", "infer", "backend"]
def slope(i):
    # Least squares over every sample after the warm-up, MiB per minute: memory that
    # follows what a run holds swings with it, so two samples say little.
    mt = sum(r[0] for r in warm) / len(warm)
    mv = sum(r[i] for r in warm) / len(warm)
    var = sum((r[0] - mt) ** 2 for r in warm)
    return 60.0 * sum((r[0] - mt) * (r[i] - mv) for r in warm) / var if var > 0 else 0.0
def mean_of(rs, i):
    return sum(r[i] for r in rs) / len(rs) if rs else float("nan")
head = [r for r in warm if r[0] < first[0] + 60]
tail = [r for r in warm if r[0] > last[0] - 60]
print(json.dumps({"soak_s": rows[-1][0], "after_s": first[0],
    "rss_mib_first": dict(zip(names, first[1:])), "rss_mib_last": dict(zip(names, last[1:])),
    "rss_mib_max": {n: max(r[i + 1] for r in warm) for i, n in enumerate(names)},
    "rss_mib_first_minute_mean": {n: round(mean_of(head, i + 1), 1) for i, n in enumerate(names)},
    "rss_mib_last_minute_mean": {n: round(mean_of(tail, i + 1), 1) for i, n in enumerate(names)},
    "growth_mib_per_min": {n: round(slope(i + 1), 2) for i, n in enumerate(names)}}))
'
