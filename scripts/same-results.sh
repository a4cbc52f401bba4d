#!/usr/bin/env bash
# Six short `rvipe run`s over the tracker's paths (descriptor, oracle with ARK, oracle
# depth prior, known intrinsics, no features with a --config file) and the md5 of every
# trajectory.txt, intrinsics.json and map.bin, into OUT/hashes.txt: run it with the
# binary of two commits and diff the two files to show a change leaves results alone.
#   scripts/same-results.sh RVIPE_BINARY OUT [sections|flat]
# `flat` writes the --config file with the parameter names from before they sat in
# sections (commits up to 1cae81d). OUT is replaced. Run from the repository root.
set -euo pipefail
bin=$1 root=$2 style=${3:-sections}
rm -rf "$root"
mkdir -p "$root"
if [ "$style" = flat ]; then
  printf '[tracker]\nkeyframe_rotation_share = 0.3\nrefine_rounds = 1\nanchors = 8\nprior_min_agreement = 0.5\n' >"$root/c.toml"
else
  printf '[tracker.keyframes]\nrotation_share = 0.3\n[tracker.ba]\nrefine_rounds = 1\n[tracker.anchors]\ncount = 8\n[tracker.priors]\nmin_agreement = 0.5\n' >"$root/c.toml"
fi
one() {
  local name=$1
  shift
  "$bin" run --out "$root/$name" --frames 120 "$@" >"$root/$name.log" 2>&1
  echo "$name: done"
}
one xyz_desc --input sim:walking_xyz --features descriptor
one rpy_desc --input sim:walking_rpy --features descriptor
one static_ark --input sim:walking_static --features oracle --kernel ark:0.3
one sit_prior --input sim:sitting_xyz --features oracle --depth-prior oracle
one xyz_K --input sim:walking_xyz:seed=3 --features descriptor --intrinsics 535.4,539.2,320.1,247.6
one halfsphere_cfg --input sim:walking_halfsphere --features none --config "$root/c.toml"
(cd "$root" && md5sum */trajectory.txt */intrinsics.json */map.bin >hashes.txt)
echo "$root/hashes.txt"
