#!/usr/bin/env bash
# `make unit`: the suite in three lanes at once (the lanes: test/conftest.py), each in a private
# network namespace of its own (test/run_isolated.sh) with its own block of domain ids, and at
# its own CPU priority: the wall-clock loops (timing asserted) first, the lock-step node tests
# next, the in-process tests last (they only use what the others leave). Each lane's output is
# printed as it ends; the exit code is non-zero if any lane failed. Ctrl-C stops every lane.
# Usage: test/lanes.sh PYTHON [pytest args...]
set -uo pipefail
py=$1
shift
here=$(cd "$(dirname "$0")" && pwd)
logs=$(mktemp -d /tmp/gpc_ros_lanes.XXXXXX)
# lane nice domain-base
lanes=('wallclock 0 10' 'dds 10 60' 'cpu 19 180')
declare -A pid_lane
for spec in "${lanes[@]}"; do
  read -r lane nice base <<<"$spec"
  GPC_TEST_DOMAIN_BASE=$base nice -n "$nice" bash "$here/run_isolated.sh" "$py" -m pytest -q \
    -n 1 --lane "$lane" --basetemp "$logs/tmp_$lane" "$@" "$here" >"$logs/$lane.log" 2>&1 &
  pid_lane[$!]=$lane
done
stop() {
  kill -INT "${!pid_lane[@]}" 2>/dev/null
  wait
  echo "lanes: stopped; logs in $logs" >&2
  exit 130
}
trap stop INT TERM
echo "lanes: ${lanes[*]%% *} running (logs in $logs)"
failed=()
for _ in "${lanes[@]}"; do
  wait -n -p done_pid
  code=$?
  lane=${pid_lane[$done_pid]}
  echo "=== lane $lane (exit $code) ==="
  cat "$logs/$lane.log"
  [ "$code" -eq 0 ] || failed+=("$lane")
done
if [ "${#failed[@]}" -gt 0 ]; then
  echo "lanes: FAILED: ${failed[*]} (logs in $logs)"
  exit 1
fi
rm -rf "$logs"
echo 'lanes: all passed'
