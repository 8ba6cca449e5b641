#!/usr/bin/env bash
# The memory soak: the three processes of the virtual cell (virtual-robot at 500 Hz, tracker-sim at
# 1 kHz, run) for DURATION_S seconds (600 by default) on the demo's multi-hole program repeated;
# every 30 s the RSS (kB), threads and open file descriptors of each process, as CSV on stdout.
# Usage: bench/scripts/soak.sh [DURATION_S] (TRUEPOSE=path/to/truepose; the release build by default)
set -euo pipefail
cd "$(dirname "$0")/../.."
duration=${1:-600}
bin=${TRUEPOSE:-target/release/truepose}
dir=$(mktemp -d /tmp/truepose-soak.XXXXXX)
domain="soak$$"
trap 'kill $(jobs -p) 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$dir"' EXIT
"$bin" demo --preset ideal --dir "$dir/demo" --skip-online >/dev/null
{ head -1 "$dir/demo/holes.csv"; for _ in $(seq 1 $((duration / 20))); do tail -n +2 "$dir/demo/holes.csv"; done; } >"$dir/long.csv"
"$bin" virtual-robot --domain "$domain" >"$dir/robot.log" 2>&1 &
robot=$!
"$bin" tracker-sim --domain "$domain" --rate-hz 1000 >"$dir/tracker.log" 2>&1 &
tracker=$!
"$bin" run --quiet --domain "$domain" --calibration "$dir/demo/cal.json" --program "$dir/long.csv" \
  --branch right,up,noflip --robot-timeout-ms 300 --duration-s "$duration" >"$dir/run.log" 2>&1 &
run=$!
echo "t_s,process,rss_kb,threads,fds"
for t in $(seq 0 30 "$duration"); do
  [ "$t" -gt 0 ] && sleep 30
  for p in run:$run virtual-robot:$robot tracker-sim:$tracker; do
    name=${p%%:*}; pid=${p##*:}
    [ -d "/proc/$pid" ] || continue
    rss=$(awk '/^VmRSS:/{print $2}' "/proc/$pid/status")
    threads=$(awk '/^Threads:/{print $2}' "/proc/$pid/status")
    fds=$(ls "/proc/$pid/fd" | wc -l)
    echo "$t,$name,$rss,$threads,$fds"
  done
done
wait "$run"
tail -n 3 "$dir/run.log" >&2
