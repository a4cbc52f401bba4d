#!/usr/bin/env bash
# Checks the units with systemd-analyze verify, against the binary this checkout built
# (verify needs ExecStart= to name an executable that exists).
set -euo pipefail
cd "$(dirname "$0")/.."
bin="$PWD/target/release/rvipe"
[ -x "$bin" ] || bin="$PWD/target/debug/rvipe"
[ -x "$bin" ] || { echo "build rvipe first (cargo build -p rvipe)" >&2; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for unit in systemd/*.service systemd/*.target; do
    sed "s#/usr/local/bin/rvipe#$bin#" "$unit" > "$tmp/$(basename "$unit")"
done
out=$(SYSTEMD_LOG_LEVEL=notice systemd-analyze verify --man=no "$tmp"/*.service "$tmp"/*.target 2>&1 || true)
# Lines about the machine's own units are not ours.
ours=$(printf '%s\n' "$out" | grep -F "$tmp" || true)
if [ -n "$ours" ]; then
    printf '%s\n' "$ours" >&2
    exit 1
fi
echo "systemd units verified: $(ls systemd/*.service systemd/*.target | xargs -n1 basename | tr '\n' ' ')"
