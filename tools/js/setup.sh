#!/bin/sh
# JavaScript set-up (build and test time only): install the pinned npm packages of tools/js into
# build/js (npm ci: exact versions from package-lock.json), then bundle three.js for the web player
# into src/modaldef/export/_web/ (gitignored; `modaldef export -o OUT.html` inlines it).
# Needs Node >= 18 and npm.  Nothing here runs when modaldef runs.
set -eu
cd "$(dirname "$0")/../.."
command -v node >/dev/null || { echo "tools/js/setup.sh: Node.js is missing (Debian: apt-get install nodejs npm)" >&2; exit 1; }
mkdir -p build/js
if ! cmp -s tools/js/package-lock.json build/js/package-lock.json || [ ! -d build/js/node_modules ]; then
  cp tools/js/package.json tools/js/package-lock.json build/js/
  (cd build/js && npm ci --no-audit --no-fund --loglevel=error)
fi
mkdir -p src/modaldef/export/_web
cp tools/js/three-entry.js build/js/
build/js/node_modules/.bin/esbuild build/js/three-entry.js --bundle --minify --format=iife \
  --legal-comments=inline --log-level=warning --outfile=src/modaldef/export/_web/three-bundle.js
