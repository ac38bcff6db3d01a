#!/usr/bin/env bash
# Builds the fuzz targets and runs each for a given time: docs/FUZZING.md.
#
#   bash fuzz/run.sh <target|all> <seconds> [libFuzzer flags...]
#
# <seconds> is libFuzzer's -max_total_time (0: no time limit, for a run
# bounded by e.g. -runs=10000000 among the extra flags). One target runs at a
# time, in one process. Each run starts from the committed seeds in
# fuzz/corpus/<target>/ plus what earlier local runs found in
# fuzz/work/<target>/ (not committed), where new inputs go; a crashing input
# is written to fuzz/artifacts/<target>/. The full libFuzzer log of a run is
# fuzz/work/<target>.log.
#
# Needs cargo-fuzz (`cargo install cargo-fuzz --locked`); installs nothing.
# Works on the stable toolchain: the targets are built without a sanitizer
# (`--sanitizer none`, coverage instrumentation only), with debug assertions
# and overflow checks (`-a`). Exits non-zero if any target crashes, hangs or
# fails to build; prints executions and executions per second per target.
set -euo pipefail
cd "$(dirname "$0")"

usage() {
  echo "usage: bash fuzz/run.sh <target|all> <seconds> [libFuzzer flags...]" >&2
  exit 2
}
[ $# -ge 2 ] || usage
which="$1"
seconds="$2"
shift 2
[[ "$seconds" =~ ^[0-9]+$ ]] || usage

if ! cargo fuzz --version >/dev/null 2>&1; then
  echo "cargo-fuzz is not installed: cargo install cargo-fuzz --locked" >&2
  exit 2
fi

FLAGS=(--sanitizer none --debug-assertions)
mapfile -t all < <(cargo fuzz list)
if [ "$which" = all ]; then
  targets=("${all[@]}")
else
  printf '%s\n' "${all[@]}" | grep -qx -- "$which" || {
    echo "unknown target '$which'; the targets are: ${all[*]}" >&2
    exit 2
  }
  targets=("$which")
fi

echo "building ${#targets[@]} target(s) ($(cargo --version))"
start=$(date +%s)
if [ "$which" = all ]; then
  cargo fuzz build "${FLAGS[@]}"
else
  cargo fuzz build "${FLAGS[@]}" "$which"
fi
echo "built in $(($(date +%s) - start)) s"

# A scratch directory in memory where there is one: history_jsonl rewrites
# its input file on every run, 40 times slower on a journaled disk.
if [ -d /dev/shm ] && [ -w /dev/shm ]; then
  scratch=$(mktemp -d -p /dev/shm mpc-fuzz.XXXXXX)
else
  scratch=$(mktemp -d)
fi
trap 'rm -rf "$scratch"' EXIT

failed=()
summary=()
for t in "${targets[@]}"; do
  mkdir -p "work/$t" "artifacts/$t"
  log="work/$t.log"
  echo "=== $t: ${seconds} s $*"
  status=0
  # history_jsonl writes its input to a file in MPC_FUZZ_SCRATCH.
  MPC_FUZZ_SCRATCH="$scratch" cargo fuzz run "${FLAGS[@]}" "$t" "work/$t" "corpus/$t" -- \
    -max_total_time="$seconds" -print_final_stats=1 -timeout=60 "$@" >"$log" 2>&1 || status=$?
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  wall=$(sed -n 's/^Done [0-9]* runs in \([0-9]*\) second.*/\1/p' "$log" | tail -1)
  line=$(printf '%-18s %12s execs %8s exec/s %6s s' "$t" "${execs:-?}" "${rate:-?}" "${wall:-?}")
  if [ "$status" -ne 0 ]; then
    failed+=("$t")
    line="$line  FAILED (exit $status)"
    echo "--- $t failed; the end of $log:"
    tail -n 60 "$log"
  fi
  echo "$line"
  summary+=("$line")
done

echo
echo "=== fuzzing summary"
printf '%s\n' "${summary[@]}"
if [ ${#failed[@]} -ne 0 ]; then
  echo "FAILED: ${failed[*]} (inputs in fuzz/artifacts/<target>/)"
  exit 1
fi
echo "${#targets[@]} passed, 0 failed"
