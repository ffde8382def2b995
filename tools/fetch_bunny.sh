#!/bin/sh
# Fetches the npm package `bunny` 1.0.1 (the Stanford bunny, "Public Domain")
# from the npm registry and checks that data/meshes/npm-bunny-1.0.1/ holds
# its files unchanged (src/data/scanned_meshes.rs compiles index.js in).
# Usage: tools/fetch_bunny.sh [--write]   (--write replaces the committed copy)
set -eu
here=$(cd "$(dirname "$0")/.." && pwd)
dest="$here/data/meshes/npm-bunny-1.0.1"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
(cd "$tmp" && npm pack --silent bunny@1.0.1 >/dev/null)
echo "381e02c74b98cf18814d7bec794726ef70b9c67e037273e82054d0043f6ae303  $tmp/bunny-1.0.1.tgz" | sha256sum -c --quiet
tar xzf "$tmp/bunny-1.0.1.tgz" -C "$tmp"
if [ "${1:-}" = "--write" ]; then
  mkdir -p "$dest"
  cp "$tmp/package/index.js" "$tmp/package/package.json" "$tmp/package/README.md" "$dest/"
  echo "wrote $dest"
else
  for f in index.js package.json README.md; do
    cmp -s "$tmp/package/$f" "$dest/$f" || { echo "$dest/$f differs from the npm package's" >&2; exit 1; }
  done
  echo "data/meshes/npm-bunny-1.0.1 is the npm package bunny@1.0.1, unchanged"
fi
