#!/usr/bin/env bash
# Checks a run folder's replay.html in headless Chromium (Debian's `chromium`, run as for a
# root sandbox): it loads offline, draws the last step, and its script reports no errors.
#
#   sim_bridge/tests/check_replay.sh <run-folder> [screenshot.png]
#   REPLAY_STEP=40 sim_bridge/tests/check_replay.sh <run-folder> shot.png   # screenshot step 40
#
# Exit 0 when the page is fine, 1 when it is not, 77 when chromium is not installed (the
# Rust test skips then). Install it with `apt-get install -y chromium`.
set -euo pipefail

dir=${1:?usage: check_replay.sh <run-folder> [screenshot.png]}
shot=${2:-}
html="$dir/replay.html"
[ -f "$html" ] || { echo "no $html" >&2; exit 1; }
browser=$(command -v chromium || command -v chromium-browser || command -v google-chrome || true)
[ -n "$browser" ] || { echo "chromium is not installed: skipping" >&2; exit 77; }

# Offline: the page must not name any URL it could fetch (the SVG namespace is an id).
urls=$(grep -Eo "(https?:)?//[A-Za-z0-9.-]+\.[a-z]{2,}[^\"' )<]*" "$html" | grep -v '^http://www.w3.org/2000/svg$' | sort -u || true)
if [ -n "$urls" ]; then
  echo "replay.html refers to an external URL:" >&2
  echo "$urls" >&2
  exit 1
fi

profile=$(mktemp -d)
log=$(mktemp)
dom=$(mktemp)
trap 'rm -rf "$profile" "$log" "$dom"' EXIT
flags=(--headless --no-sandbox --disable-gpu --disable-background-networking
       --disable-component-update --disable-sync --no-first-run --disable-extensions
       --user-data-dir="$profile" --enable-logging=stderr --v=0
       --virtual-time-budget=3000 --window-size=1400,900)

url="file://$(cd "$(dirname "$html")" && pwd)/$(basename "$html")"
timeout 60 "$browser" "${flags[@]}" --dump-dom "$url" >"$dom" 2>"$log" || {
  echo "chromium failed:" >&2; tail -20 "$log" >&2; exit 1; }

fail=0
grep -q 'data-ready="1"' "$dom" || { echo "the page did not finish drawing (data-ready != 1)" >&2; fail=1; }
grep -q 'data-errors="0"' "$dom" || { echo "the page caught script errors:" >&2; grep -o '<div id="errors"[^<]*' "$dom" >&2 || true; fail=1; }
last=$(grep -o 'data-last="[0-9]*"' "$dom" | head -1 | tr -dc 0-9)
step=$(grep -o 'data-step="[0-9]*"' "$dom" | head -1 | tr -dc 0-9)
if [ -z "$last" ] || [ "$step" != "$last" ]; then
  echo "the page does not show the last step (step=$step last=$last)" >&2; fail=1
fi
grep -q '<polygon' "$dom" || { echo "no obstacles drawn" >&2; fail=1; }
grep -q '<rect x="-' "$dom" || { echo "no vehicle drawn" >&2; fail=1; }
# Console errors (uncaught exceptions, failed loads) as Chromium logs them.
if grep -E 'CONSOLE.*(Uncaught|Error|error)|Failed to load resource|net::ERR_' "$log" >&2; then
  echo "console errors (above)" >&2; fail=1
fi

if [ -n "$shot" ]; then
  # REPLAY_STEP=N screenshots step N instead of the last one.
  timeout 60 "$browser" "${flags[@]}" --hide-scrollbars --screenshot="$shot" "$url${REPLAY_STEP:+#step=$REPLAY_STEP}" >/dev/null 2>>"$log" || {
    echo "screenshot failed" >&2; fail=1; }
  [ -s "$shot" ] || { echo "empty screenshot" >&2; fail=1; }
fi

if [ "$fail" = 0 ]; then
  echo "replay.html ok: step $step of $last, no script errors"
fi
exit "$fail"
