#!/usr/bin/env bash
# Render a pulsefit report (index.html) in headless Chromium and save a PNG screenshot.
# Usage: scripts/screenshot-report.sh REPORT_DIR [OUT.png] [WIDTHxHEIGHT]
# Needs Debian's chromium (apt-get install -y chromium). Fails if the page cannot be rendered.
set -euo pipefail
dir=${1:?report directory}
out=${2:-$dir/screenshot.png}
size=${3:-1400,2400}
[ -f "$dir/index.html" ] || { echo "no $dir/index.html" >&2; exit 1; }
browser=$(command -v chromium || command -v chromium-browser || true)
[ -n "$browser" ] || { echo "chromium not installed (apt-get install -y chromium)" >&2; exit 1; }
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
"$browser" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$profile" --hide-scrollbars --window-size="$size" \
  --screenshot="$(realpath -m "$out")" "file://$(realpath "$dir")/index.html" >/dev/null 2>&1
[ -s "$out" ] || { echo "chromium wrote no screenshot" >&2; exit 1; }
echo "screenshot: $out"
