#!/usr/bin/env bash
# Before the device call (training/gpu/README.md): puts a stripped copy of the release `meshpad`
# binary in .gpu-carry/ (ignored through .git/info/exclude, travels as `carry`), and checks that
# the working tree that travels stays under the device tool's 64 MiB.
#
#   training/gpu/prepare.sh [PATH/TO/meshpad]     (default: target/release/meshpad, else
#                                                  $CARGO_TARGET_DIR/release/meshpad)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
cd "$ROOT"
src=${1:-}
if [ -z "$src" ]; then
  for c in target/release/meshpad "${CARGO_TARGET_DIR:-/nonexistent}/release/meshpad"; do
    [ -x "$c" ] && { src=$c; break; }
  done
fi
[ -n "$src" ] && [ -x "$src" ] || {
  echo "no release meshpad binary: cargo build --release -p meshpad-cli, or pass its path" >&2
  exit 1
}
# the binary must be as new as the sources it is built from (the dataset generator, the engine):
# the last commit that touched them, and no uncommitted change to them
newest=$(git log -1 --format=%ct -- '*.rs' Cargo.lock)
if [ "$(stat -c %Y "$src")" -lt "${newest:-0}" ] || [ -n "$(git status --porcelain -- '*.rs')" ]; then
  echo "WARNING: $src may be older than the Rust sources (last change: commit" \
       "$(git log -1 --format='%h %ci' -- '*.rs' Cargo.lock), or uncommitted .rs" \
       "changes): rebuild it first (cargo build --release -p meshpad-cli)" >&2
fi
exclude="$(git rev-parse --git-common-dir)/info/exclude"
mkdir -p "$(dirname "$exclude")"
grep -qxF '/.gpu-carry/' "$exclude" 2> /dev/null || echo '/.gpu-carry/' >> "$exclude"
mkdir -p .gpu-carry
strip -o .gpu-carry/meshpad.tmp "$src"
mv -f .gpu-carry/meshpad.tmp .gpu-carry/meshpad
.gpu-carry/meshpad --version > /dev/null
git check-ignore -q .gpu-carry/meshpad || { echo ".gpu-carry/ is not ignored" >&2; exit 1; }

bin=$(stat -c %s .gpu-carry/meshpad)
# what travels: tracked files, untracked files git does not ignore, and the carried folder
tree=$( { git ls-files -z; git ls-files -z --others --exclude-standard; } \
        | xargs -0 -r stat -c %s 2> /dev/null | awk '{ s += $1 } END { print s + 0 }')
total=$(( tree + bin ))
limit=$(( 64 * 1024 * 1024 ))
printf 'stripped meshpad: %d bytes (%.1f MiB; unstripped %.1f MiB)\n' "$bin" \
  "$(awk "BEGIN { print $bin / 1048576 }")" "$(awk "BEGIN { print $(stat -c %s "$src") / 1048576 }")"
printf 'working tree that travels: %.1f MiB + carry %.1f MiB = %.1f MiB (limit 64 MiB)\n' \
  "$(awk "BEGIN { print $tree / 1048576 }")" "$(awk "BEGIN { print $bin / 1048576 }")" \
  "$(awk "BEGIN { print $total / 1048576 }")"
if [ "$total" -gt $(( limit - 4 * 1024 * 1024 )) ]; then
  echo "too close to the 64 MiB limit: remove large untracked files first" >&2
  exit 1
fi
echo "ready: carry [\".gpu-carry\"], command in training/gpu/README.md"
