#!/usr/bin/env bash
# Kill test: `rvipe run` and each daemon stage killed with SIGKILL at random times.
# After every kill each output in the folder must parse (trajectory.txt, keyframes.txt,
# report.json, intrinsics.json, map.bin with its checksum), and the trajectory must hold
# every frame up to the newest keyframe the report names once the warm-up is solved
# (before it, frames have no poses): at most the frames since the last keyframe are lost. Prints one line per kill and a summary; exits non-zero on the
# first output that does not parse.
#
#   scripts/kill.sh                 20 kills of `rvipe run`, 20 of the daemon's stages
#   KILLS=50 scripts/kill.sh        more
#   RVIPE_BIN=target/debug/rvipe    another binary (default: target/release/rvipe)
#
# Takes about 3 minutes with the release binary; not part of CI (the CLI tests cover
# one kill of each kind).
set -euo pipefail
cd "$(dirname "$0")/.."

bin=${RVIPE_BIN:-./target/release/rvipe}
kills=${KILLS:-20}
input=${INPUT:-sim:static_xyz:320x240}
[ -x "$bin" ] || { echo "kill: $bin not built (bash scripts/setup.sh)" >&2; exit 1; }
work=$(mktemp -d)
prefix="rvipe-kill-$$"
pids=()
cleanup() {
    for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null || true; done
    rm -rf "$work"
}
trap cleanup EXIT
export RVIPE_LOG=error

# check OUT [strict]: prints "poses keyframes report_frames"; fails on a file that does
# not parse or, with strict (`rvipe run`, whose report is written at each keyframe after
# the trajectory), a trajectory shorter than the report says once it is initialised.
check() {
    python3 - "$1" "${2:-}" <<'PY'
import json, os, struct, sys, zlib
out, strict = sys.argv[1], sys.argv[2] == "strict"
def path(name):
    p = os.path.join(out, name)
    return p if os.path.exists(p) else None
poses = 0
if path("trajectory.txt"):
    stamps = []
    for line in open(path("trajectory.txt")):
        if line.startswith("#") or not line.strip():
            continue
        fields = line.split()
        assert len(fields) == 8, f"torn line: {line!r}"
        stamps.append(float(fields[0]))
        [float(x) for x in fields[1:]]
    assert all(a < b for a, b in zip(stamps, stamps[1:])), "stamps not increasing"
    poses = len(stamps)
keyframes = 0
if path("keyframes.txt"):
    keyframes = sum(1 for l in open(path("keyframes.txt")) if float(l) >= 0)
frames, initialised = 0, False
if path("report.json"):
    report = json.load(open(path("report.json")))
    frames = report.get("frames", 0)
    initialised = report.get("initialised") is True
if path("intrinsics.json"):
    k = json.load(open(path("intrinsics.json")))
    assert k["fx"] > 0 and k["fy"] > 0
if path("map.bin"):
    b = open(path("map.bin"), "rb").read()
    assert b[:8] == b"RVIPEMAP", "map magic"
    (version,) = struct.unpack("<I", b[8:12])
    if version >= 3:
        (crc,) = struct.unpack("<I", b[-4:])
        assert zlib.crc32(b[:-4]) == crc, "map checksum"
# Before the warm-up's solve the frames have no poses yet: nothing to lose.
assert poses >= frames or not (strict and initialised), f"{poses} poses, the report says {frames} frames tracked"
print(poses, keyframes, frames)
PY
}

sleep_random() { sleep "$(awk -v r="$RANDOM" -v lo="$1" -v hi="$2" 'BEGIN { printf "%.2f", lo + (hi - lo) * r / 32767 }')"; }

echo "== rvipe run, $kills kills"
run_ok=0
for i in $(seq 1 "$kills"); do
    out="$work/run-$i"
    "$bin" run --input "$input" --frames 100000 --features none --save-every 2 --out "$out" >/dev/null 2>&1 &
    pid=$!
    sleep_random 1 8
    kill -9 "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
    counts=$(check "$out" strict)
    read -r poses keyframes frames <<<"$counts"
    echo "run kill $i: $poses poses, $keyframes keyframes, report at $frames frames"
    run_ok=$((run_ok + 1))
done

echo "== daemon stages, $kills kills"
out="$work/daemon"
start() {
    case $1 in
        capture) "$bin" capture --prefix "$prefix" --input "$input" --rate 20 >/dev/null 2>&1 & ;;
        infer) "$bin" infer --prefix "$prefix" --features descriptor >/dev/null 2>&1 & ;;
        backend) "$bin" backend --prefix "$prefix" --input "$input" --save-every 2 --out "$out" >/dev/null 2>&1 & ;;
    esac
    echo $!
}
declare -A stage_pid
for s in backend infer capture; do stage_pid[$s]=$(start "$s"); pids+=("${stage_pid[$s]}"); done
daemon_ok=0
stages=(capture infer backend)
for i in $(seq 1 "$kills"); do
    sleep_random 2 6
    s=${stages[$((RANDOM % 3))]}
    kill -9 "${stage_pid[$s]}" 2>/dev/null || true
    wait "${stage_pid[$s]}" 2>/dev/null || true
    counts=$(check "$out")
    read -r poses keyframes frames <<<"$counts"
    stage_pid[$s]=$(start "$s")
    pids+=("${stage_pid[$s]}")
    echo "daemon kill $i ($s): $poses poses, $keyframes keyframes, report at $frames frames"
    daemon_ok=$((daemon_ok + 1))
done
for s in capture infer backend; do kill -TERM "${stage_pid[$s]}" 2>/dev/null || true; done
for s in capture infer backend; do wait "${stage_pid[$s]}" 2>/dev/null || true; done
segments=0
for seg in "$out"/segments/*/; do
    [ -d "$seg" ] || continue
    check "$seg" >/dev/null
    segments=$((segments + 1))
done
check "$out" >/dev/null
echo "kill: rvipe run $run_ok/$kills kills left outputs that parse; daemon $daemon_ok/$kills; $segments kept segments parse"
