#!/usr/bin/env bash
# `make unit`: the suite in three lanes (the lanes: test/conftest.py), each in a private network
# namespace of its own (test/run_isolated.sh) with its own block of domain ids. Each lane's
# output is printed as it ends; the exit code is non-zero if any lane failed. Ctrl-C stops
# every lane.
# Usage: test/lanes.sh PYTHON [pytest args...]
set -uo pipefail
py=$1
shift
here=$(cd "$(dirname "$0")" && pwd)
logs=$(mktemp -d /tmp/gpc_ros_lanes.XXXXXX)
# The wall-clock lane runs beside the lock-step node tests and the in-process tests (nice 19:
# they take what the node tests leave), its node processes at a real-time priority
# (GPC_ROS_RT_PRIORITY=1: SCHED_RR, as a control loop would run on the plant's computer; the
# tests' own processes and their in-process reference runs at the normal one: with the whole
# lane under SCHED_RR, a reference run on both cores starved a lock-step test past its 1 s
# timeout). Where a real-time priority cannot be had (not root), two phases: the other two
# lanes, then the wall-clock lane alone; beside the other lanes at the normal priority its
# processes were late often enough to fail one or two of its tests in 3 of 4 fresh-clone runs
# (a sample missed, a u past the plant's deadline).
# spec: lane nice domain-base [rt]
if chrt -r 1 true 2>/dev/null; then
  phases=('wallclock 0 10 rt|dds 0 60|cpu 19 180')
else
  phases=('dds 0 60|cpu 19 180' 'wallclock 0 10')
fi
pids=()
stop() {
  kill -INT "${pids[@]}" 2>/dev/null
  wait
  echo "lanes: stopped; logs in $logs" >&2
  exit 130
}
trap stop INT TERM
failed=()
for phase in "${phases[@]}"; do
  IFS='|' read -r -a specs <<<"$phase"
  declare -A pid_lane=()
  pids=()
  for spec in "${specs[@]}"; do
    read -r lane nice base rt <<<"$spec"
    GPC_ROS_RT_PRIORITY=${rt:+1} GPC_TEST_DOMAIN_BASE=$base nice -n "$nice" \
      bash "$here/run_isolated.sh" "$py" -m pytest -q \
      -n 1 --lane "$lane" --basetemp "$logs/tmp_$lane" "$@" "$here" >"$logs/$lane.log" 2>&1 &
    pid_lane[$!]=$lane
    pids+=("$!")
  done
  echo "lanes: ${specs[*]%% *} running (logs in $logs)"
  for _ in "${specs[@]}"; do
    wait -n -p done_pid
    code=$?
    lane=${pid_lane[$done_pid]}
    echo "=== lane $lane (exit $code) ==="
    cat "$logs/$lane.log"
    [ "$code" -eq 0 ] || failed+=("$lane")
  done
  unset pid_lane
done
if [ "${#failed[@]}" -gt 0 ]; then
  echo "lanes: FAILED: ${failed[*]} (logs in $logs)"
  exit 1
fi
rm -rf "$logs"
echo 'lanes: all passed'
