#!/usr/bin/env bash
# Runs every fuzz target (or the ones named after SECONDS) for SECONDS each (default 60)
# on the stable toolchain: installs cargo-fuzz if it is missing, builds without a
# sanitizer (`--sanitizer none`, the mode that needs no nightly), and prints executions,
# exec/s and findings per target. Exits 1 if any target found something.
#
#   fuzz/run.sh                 # every target, 60 s each
#   fuzz/run.sh 600             # every target, 10 min each
#   fuzz/run.sh 120 sse answer  # two targets
#
# The committed seeds (fuzz/corpus/TARGET) are read, never written: what a run discovers
# goes to a working corpus under the target dir ($CARGO_TARGET_DIR, default
# fuzz/target), kept between runs. Crashes go to fuzz/artifacts/TARGET/ (see README.md).
set -euo pipefail

secs="${1:-60}"
shift || true
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
cd "$root"

all=(sse domain_json problem_json answer method_toml bus_decode actuator_decode goal_decode)
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=("${all[@]}")

CARGO_FUZZ_VERSION=0.13.2
if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "==> installing cargo-fuzz $CARGO_FUZZ_VERSION"
    cargo install cargo-fuzz --locked --version "$CARGO_FUZZ_VERSION"
fi

tgt="${CARGO_TARGET_DIR:-$here/target}"
work="$tgt/fuzz-work"
logs="$tgt/fuzz-logs"
mkdir -p "$work" "$logs"

echo "==> building the fuzz targets (stable, --sanitizer none)"
cargo fuzz build --sanitizer none

summary=()
found=0
for t in "${targets[@]}"; do
    mkdir -p "$work/$t"
    dict=()
    [ -f "$here/dicts/$t.dict" ] && dict=("-dict=$here/dicts/$t.dict")
    log="$logs/$t.log"
    echo "==> $t for ${secs}s (log: $log)"
    set +e
    cargo fuzz run --sanitizer none "$t" "$work/$t" "$here/corpus/$t" -- \
        -max_total_time="$secs" -timeout=10 -rss_limit_mb=4096 -print_final_stats=1 \
        "${dict[@]}" >"$log" 2>&1
    rc=$?
    set -e
    runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
    cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
    if [ "$rc" -eq 0 ]; then
        verdict="no finding"
    else
        found=1
        artifact=$(sed -n 's/^artifact_prefix=.*Test unit written to \(.*\)$/\1/p; s/^.*Test unit written to \(.*\)$/\1/p' "$log" | tail -1)
        panic=$(grep -m1 -A1 "panicked at" "$log" | tail -1)
        verdict="FINDING (exit $rc): ${panic:-see log} ${artifact:+-> $artifact}"
    fi
    line=$(printf '%-16s %12s runs %8s exec/s  cov %6s  %s' "$t" "${runs:-?}" "${rate:-?}" "${cov:-?}" "$verdict")
    echo "$line"
    summary+=("$line")
done

echo
echo "==> summary (${secs}s per target)"
printf '%s\n' "${summary[@]}"
exit "$found"
