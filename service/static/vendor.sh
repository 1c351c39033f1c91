#!/usr/bin/env bash
# Vendors the browser assets named in vendor.lock (three.js and its OrbitControls for the viewer, Swagger UI
# and ReDoc for /docs and /redoc) from the npm registry into service/static/vendor/, at build time: the
# service never loads them from a CDN. The folder is not committed; the README set-up, .ci/run and the
# Dockerfile run this script. Each tarball is checked against the sha512 recorded in the lock before a
# file of it is used. Nothing to do (and no network needed) when vendor/ already holds this lock's files.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
lock="$here/vendor.lock"
dest="$here/vendor"
if [[ -f "$dest/.lock" ]] && cmp -s "$lock" "$dest/.lock"; then
  echo "vendor.sh: $dest is up to date"
  exit 0
fi
command -v npm >/dev/null || { echo "vendor.sh: npm is needed (Debian: apt-get install -y npm)" >&2; exit 1; }
work="$(mktemp -d)"
trap 'rm -rf "$work" "$dest.new"' EXIT
rm -rf "$dest.new"
mkdir -p "$dest.new"
while read -r name version integrity files; do
  [[ -z "$name" || "$name" == \#* ]] && continue
  tarball="$(cd "$work" && npm pack --silent "$name@$version" | tail -n 1)"
  actual="sha512-$(python3 -c 'import base64, hashlib, sys; print(base64.b64encode(hashlib.sha512(open(sys.argv[1], "rb").read()).digest()).decode())' "$work/$tarball")"
  if [[ "$actual" != "$integrity" ]]; then
    echo "vendor.sh: $name@$version has integrity $actual, vendor.lock records $integrity" >&2
    exit 1
  fi
  mkdir -p "$work/$name"
  tar -xzf "$work/$tarball" -C "$work/$name"
  for pair in $files; do
    mkdir -p "$(dirname "$dest.new/${pair#*:}")"
    cp "$work/$name/package/${pair%%:*}" "$dest.new/${pair#*:}"
  done
  echo "vendor.sh: $name@$version"
done < "$lock"
cp "$lock" "$dest.new/.lock"
rm -rf "$dest"
mv "$dest.new" "$dest"
