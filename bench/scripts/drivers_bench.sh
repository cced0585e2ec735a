#!/usr/bin/env bash
# pace-drivers benchmarks: cycle wake-up latency next to cyclictest (same priority, interval
# and core, same session), idle and under `stress-ng --cpu 2 --io 1 --vm 1`, then the
# iceoryx2 command -> state round trip between threads and between processes.
#
# Usage: bench/scripts/drivers_bench.sh            (as root: SCHED_FIFO, mlockall, apt)
#   SECS=20 ROUNDS=3 INTERVAL=1000 PRIO=80 CORE=0 ITERS=5000 OUT=/tmp/pace-drivers-bench
# Results: $OUT/*.txt (raw) and $OUT/summary.txt; see bench/DRIVERS.md.
set -euo pipefail
cd "$(dirname "$0")/../.."

SECS=${SECS:-20}
INTERVAL=${INTERVAL:-1000}
PRIO=${PRIO:-80}
CORE=${CORE:-0}
ITERS=${ITERS:-5000}
ROUNDS=${ROUNDS:-3}
OUT=${OUT:-${TMPDIR:-/tmp}/pace-drivers-bench}
mkdir -p "$OUT"

if ! command -v cyclictest >/dev/null || ! command -v stress-ng >/dev/null; then
    echo "==> installing rt-tests and stress-ng"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq rt-tests stress-ng
fi

echo "==> building"
cargo build --release -q -p pace-bench --bin drivers_jitter --bin drivers_rtt
BIN="${CARGO_TARGET_DIR:-target}/release"

facts() {
    echo "date: $(date -u +%FT%TZ)"
    echo "kernel: $(uname -r) $(uname -v)"
    if [[ -r /sys/kernel/debug/sched/preempt ]] && cat /sys/kernel/debug/sched/preempt >/dev/null 2>&1; then
        echo "preempt (debugfs): $(cat /sys/kernel/debug/sched/preempt)"
    fi
    if [[ -r /proc/config.gz ]]; then
        echo "kernel config: $(zcat /proc/config.gz | grep -E '^CONFIG_(PREEMPT[A-Z_]*|HZ)=' | tr '\n' ' ')"
    fi
    echo "cores: $(nproc)  cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
    echo "cyclictest: $(cyclictest --help 2>&1 | head -1)"
    echo "stress-ng: $(stress-ng --version 2>&1 | head -1)"
    echo "load before the run: $(cut -d' ' -f1-3 /proc/loadavg) (other processes on the machine count too)"
}

# Percentiles of a cyclictest histogram (-h): bucket k = [k, k+1) us, reported as its upper
# edge k+1, the same convention as pace-drivers' LatencyHistogram below 1 ms.
cyclictest_summary() {
    python3 - "$1" "$2" <<'EOF'
import json, math, sys
path, label = sys.argv[1], sys.argv[2]
counts, overflow, maxlat = {}, 0, None
for line in open(path):
    if line.startswith('#'):
        if line.startswith('# Histogram Overflows:'):
            overflow = int(line.split(':')[1].split()[0])
        if line.startswith('# Max Latencies:'):
            maxlat = int(line.split(':')[1].split()[0])
        continue
    parts = line.split()
    if len(parts) >= 2 and parts[0].isdigit():
        counts[int(parts[0])] = counts.get(int(parts[0]), 0) + int(parts[1])
n = sum(counts.values()) + overflow
def pct(q):
    rank = max(1, math.ceil(q * n))
    seen = 0
    for k in sorted(counts):
        seen += counts[k]
        if seen >= rank:
            return min(k + 1, maxlat if maxlat is not None else k + 1)
    return maxlat
print(json.dumps({"bench": "cyclictest", "label": label, "cycles": n,
                  "p50_us": pct(0.5), "p90_us": pct(0.9), "p99_us": pct(0.99),
                  "p999_us": pct(0.999), "max_us": maxlat, "overflow": overflow}))
EOF
}

run_pace() {
    local tag=$1
    echo "==> [$tag] pace-drivers cycle, ${SECS}s at ${INTERVAL}us, prio $PRIO, core $CORE"
    "$BIN/drivers_jitter" --secs "$SECS" --interval-us "$INTERVAL" --prio "$PRIO" --core "$CORE" \
        --with-actuator --label "$tag" | tee "$OUT/pace_$tag.txt"
}

run_cyclictest() {
    local tag=$1
    echo "==> [$tag] cyclictest -m -p $PRIO -i $INTERVAL -a $CORE -t 1 -D ${SECS}s"
    # -h 100000: 1 us buckets up to 100 ms; empty buckets are dropped from the saved file.
    cyclictest -m -p "$PRIO" -i "$INTERVAL" -a "$CORE" -t 1 -D "${SECS}s" -q -h 100000 \
        | awk '/^#/ || $2 + 0 > 0' > "$OUT/cyclictest_$tag.hist"
    cyclictest_summary "$OUT/cyclictest_$tag.hist" "$tag" | tee "$OUT/cyclictest_$tag.txt"
}

# ROUNDS back-to-back pairs, alternating which tool goes first, so that a change in the
# machine's background load does not favour one of them.
run_pairs() {
    local label=$1
    for r in $(seq 1 "$ROUNDS"); do
        echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)" | tee "$OUT/load_${label}_$r.txt"
        if (( r % 2 )); then
            run_pace "${label}_$r"; run_cyclictest "${label}_$r"
        else
            run_cyclictest "${label}_$r"; run_pace "${label}_$r"
        fi
    done
}

{
    facts
} | tee "$OUT/machine.txt"

run_pairs idle

echo "==> starting stress-ng --cpu 2 --io 1 --vm 1"
stress-ng --cpu 2 --io 1 --vm 1 --vm-bytes 256M --timeout $((SECS * 2 * ROUNDS + 60))s >"$OUT/stress.log" 2>&1 &
STRESS=$!
trap 'kill $STRESS 2>/dev/null || true' EXIT
sleep 3
run_pairs stress
kill $STRESS 2>/dev/null || true
wait $STRESS 2>/dev/null || true
trap - EXIT

echo "==> iceoryx2 round trips ($ITERS each) and kill -9 -> Lost detection"
"$BIN/drivers_rtt" --iters "$ITERS" --prio "$PRIO" | tee "$OUT/rtt.txt"

echo "==> summary"
python3 - "$OUT" "$ROUNDS" <<'EOF' | tee "$OUT/summary.txt"
import json, sys, os
out = sys.argv[1]
def last_json(path):
    for line in reversed(open(path).read().splitlines()):
        if line.startswith('{'):
            return json.loads(line)
print(open(os.path.join(out, 'machine.txt')).read().strip())
rounds = int(sys.argv[2])
for label in ('idle', 'stress'):
    ratios = []
    for r in range(1, rounds + 1):
        tag = f"{label}_{r}"
        p = last_json(os.path.join(out, f'pace_{tag}.txt'))
        c = last_json(os.path.join(out, f'cyclictest_{tag}.txt'))
        load = open(os.path.join(out, f'load_{tag}.txt')).read().split(':')[1].strip()
        ratio = p['p99_us'] / c['p99_us']
        ratios.append(ratio)
        print(f"{tag:8} load {load}")
        print(f"{tag:8} pace-drivers p50 {p['p50_us']:.0f} p90 {p['p90_us']:.0f} p99 {p['p99_us']:.0f} p99.9 {p['p999_us']:.0f} max {p['max_us']:.0f} us (n={p['cycles']}, missed {p['missed']})")
        print(f"{tag:8} cyclictest   p50 {c['p50_us']} p90 {c['p90_us']} p99 {c['p99_us']} p99.9 {c['p999_us']} max {c['max_us']} us (n={c['cycles']})")
        print(f"{tag:8} p99 ratio pace/cyclictest = {ratio:.2f}")
    ratios.sort()
    print(f"{label:8} p99 ratio per round {', '.join(f'{x:.2f}' for x in ratios)}; median {ratios[len(ratios) // 2]:.2f}")
for line in open(os.path.join(out, 'rtt.txt')):
    if line.startswith('{'):
        r = json.loads(line)
        if r['bench'] == 'drivers_rtt':
            print(f"rtt {r['mode']:9} p50 {r['p50_us']:.1f} p99 {r['p99_us']:.1f} p99.9 {r['p999_us']:.1f} max {r['max_us']:.1f} us (n={r['n']})")
        else:
            print(f"kill -9 -> Lost: min {r['min_ms']:.1f} p50 {r['p50_ms']:.1f} max {r['max_ms']:.1f} ms (liveness timeout {r['liveness_timeout_ms']:.0f} ms, n={r['n']})")
EOF
