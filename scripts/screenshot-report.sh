#!/usr/bin/env bash
# Render a pulsefit report (index.html) in headless Chromium.
#   scripts/screenshot-report.sh REPORT_DIR [OUT.png] [WIDTH,HEIGHT]   save a PNG screenshot
#     (default 1400 wide and the whole page high, as the self-test measures it)
#   scripts/screenshot-report.sh --check REPORT_DIR                     run the page's self-test
# The self-test (index.html#selftest, in the report's script) reads the page back: every
# static figure's axis labels carry units, every budget bar has a band label, θ_b is marked
# on the fold, and a scripted zoom of the interactive spectrum changes its visible range.
# It prints the checks and exits 1 if one fails. Needs Debian's chromium
# (apt-get install -y chromium); exits 3 when it is not installed.
set -euo pipefail
check=0
if [ "${1:-}" = "--check" ]; then check=1; shift; fi
dir=${1:?report directory}
[ -f "$dir/index.html" ] || { echo "no $dir/index.html" >&2; exit 1; }
browser=$(command -v chromium || command -v chromium-browser || true)
[ -n "$browser" ] || { echo "chromium not installed (apt-get install -y chromium)" >&2; exit 3; }
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
flags=(--headless --no-sandbox --disable-gpu --disable-quic --no-first-run
  --disable-background-networking --disable-component-update --disable-sync
  --user-data-dir="$profile" --hide-scrollbars --allow-file-access-from-files
  --virtual-time-budget=5000)
url="file://$(realpath "$dir")/index.html"
selftest() {
  "$browser" "${flags[@]}" --window-size=1400,1000 --dump-dom "$url#selftest" 2>/dev/null |
    python3 -c 'import sys,re,html
m=re.findall(r"<pre id=\"selftest\">(.*?)</pre>", sys.stdin.read(), re.S); m=m[-1] if m else None
print(html.unescape(m) if m else "selftest: no result in the page (script error?)")'
}
if [ $check = 1 ]; then
  out=$(selftest || true)
  echo "$out"
  case "$out" in *" 0 failed"*) exit 0 ;; *) exit 1 ;; esac
fi
out=${2:-$dir/screenshot.png}
size=${3:-}
if [ -z "$size" ]; then
  h=$( (selftest || true) | sed -n 's/^page height: \([0-9]*\) px$/\1/p')
  size=1400,${h:-2400}
fi
"$browser" "${flags[@]}" --window-size="$size" \
  --screenshot="$(realpath -m "$out")" "$url" >/dev/null 2>&1
[ -s "$out" ] || { echo "chromium wrote no screenshot" >&2; exit 1; }
echo "screenshot: $out"
