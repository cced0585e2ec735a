#!/usr/bin/env bash
# pace-executive pipeline benchmarks (issue 5): hand-over latency, watchdog cut latency,
# measured vs analytic pipeline time over EPISODES episodes of `pace run`, plus the
# execution cycle's wake-up latency next to cyclictest run for the same duration at the
# same priority in the same session. One run per real-time policy in RTS.
#
# Usage: bench/scripts/exec_bench.sh            (as root for --rt warn: SCHED_FIFO, mlockall, apt)
#   EPISODES=20 SCALE=0.05 METHOD=pace RTS="warn off" OUT=/tmp/pace-exec-bench
# Results: $OUT/exec_<rt>.json and .txt, $OUT/summary.txt; see bench/EXEC.md.
set -euo pipefail
cd "$(dirname "$0")/../.."

EPISODES=${EPISODES:-20}
SCALE=${SCALE:-0.05}
METHOD=${METHOD:-pace}
RTS=${RTS:-warn off}
OUT=${OUT:-${TMPDIR:-/tmp}/pace-exec-bench}
mkdir -p "$OUT"

if ! command -v cyclictest >/dev/null; then
    echo "==> installing rt-tests"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq rt-tests
fi

echo "==> building"
cargo build --release -q -p pace-bench --bin exec_pipeline
BIN="${CARGO_TARGET_DIR:-target}/release"

{
    echo "date: $(date -u +%FT%TZ)"
    echo "kernel: $(uname -r) $(uname -v)"
    if [[ -r /proc/config.gz ]]; then
        echo "kernel config: $(zcat /proc/config.gz | grep -E '^CONFIG_(PREEMPT[A-Z_]*|HZ)=' | tr '\n' ' ')"
    fi
    echo "cores: $(nproc)  cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
    echo "cyclictest: $(cyclictest --help 2>&1 | head -1)"
    echo "load before the runs: $(cut -d' ' -f1-3 /proc/loadavg) (other processes on the machine count too)"
} | tee "$OUT/machine.txt"

for rt in $RTS; do
    echo "==> [rt $rt] $EPISODES episodes of pace run, method $METHOD, time scale $SCALE, then cyclictest"
    "$BIN/exec_pipeline" --episodes "$EPISODES" --time-scale "$SCALE" --method "$METHOD" \
        --rt "$rt" --cyclictest --json-out "$OUT/exec_$rt.json" | tee "$OUT/exec_$rt.txt"
done

echo "==> summary"
{
    cat "$OUT/machine.txt"
    for rt in $RTS; do
        echo "--- rt $rt"
        # The table: from the pooled-figures header to the cyclictest line.
        sed -n '/^exec_pipeline: /,/^cyclictest (same session/p' "$OUT/exec_$rt.txt"
        grep '^note: ' "$OUT/exec_$rt.txt" || true
    done
} | tee "$OUT/summary.txt"
