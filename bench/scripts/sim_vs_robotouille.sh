#!/usr/bin/env bash
# Rust simulator (pace-sim) vs Robotouille's own Python environment, same steps, same session.
#
#   bench/scripts/sim_vs_robotouille.sh
#
# Environment knobs:
#   ROBOTOUILLE_SRC   an existing Robotouille source tree to use (else: git clone
#                     https://github.com/portal-cornell/robotouille and check out c8236a2e
#                     into a temporary folder)
#   WALKS=1 STEPS=100 random walks per synchronous instance and their length (the Python
#                     side replays every one of them)
#   ASYNC_CHECK=0     1: also replay one walk per asynchronous instance and compare the final
#                     observations (fidelity only; slow in Python on the big goal disjunctions)
#   KEEP=0            1: keep the temporary folder (venv, walk files, JSON results)
#   CARGO_TARGET_DIR  where cargo builds sim_bench (default: the workspace's target/)
#   PYTHON=python3    interpreter used to create the venv
#
# Nothing of Robotouille is copied into this repository: the source tree and the venv live in
# a temporary folder. Rendering (pygame) and the legacy PDDLGym wrapper are stubbed out by the
# replay script; stepping only needs `gym` (for gym.Env / gym.spaces.Text) and numpy.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
WALKS="${WALKS:-1}"
STEPS="${STEPS:-100}"
ASYNC_CHECK="${ASYNC_CHECK:-0}"
PYTHON="${PYTHON:-python3}"
UPSTREAM_COMMIT="c8236a2e"

WORK="$(mktemp -d -t sim-vs-robotouille.XXXXXX)"
cleanup() {
    if [[ "${KEEP:-0}" == "1" ]]; then
        echo "kept $WORK"
    else
        rm -rf "$WORK"
    fi
}
trap cleanup EXIT

echo "== machine =="
echo "date (UTC): $(date -u +%Y-%m-%dT%H:%M:%SZ)"
echo "kernel: $(uname -r)"
echo "cores: $(nproc) | CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')"
echo "load: $(cat /proc/loadavg)"

echo "== Robotouille source =="
if [[ -n "${ROBOTOUILLE_SRC:-}" ]]; then
    SRC="$(cd "$ROBOTOUILLE_SRC" && pwd)"
    echo "using ROBOTOUILLE_SRC=$SRC"
else
    SRC="$WORK/robotouille"
    git clone --quiet https://github.com/portal-cornell/robotouille "$SRC"
    git -C "$SRC" -c advice.detachedHead=false checkout --quiet "$UPSTREAM_COMMIT"
    echo "cloned portal-cornell/robotouille @ $(git -C "$SRC" rev-parse --short=8 HEAD)"
fi

echo "== venv =="
"$PYTHON" -m venv "$WORK/venv"
"$WORK/venv/bin/pip" install --quiet --disable-pip-version-check "gym==0.26.2" "numpy<2"
PY="$WORK/venv/bin/python"
"$PY" -c 'import sys, gym, numpy; print("python", sys.version.split()[0], "| gym", gym.__version__, "| numpy", numpy.__version__)' 2>/dev/null

echo "== build sim_bench (release) =="
(cd "$REPO" && cargo build --release --quiet -p pace-bench --bin sim_bench)
BIN="${CARGO_TARGET_DIR:-$REPO/target}/release/sim_bench"

INSTANCES="$REPO/sim/data/robotouille/instances"
TRACES="$REPO/sim/tests/fixtures/traces"
DOMAIN="$REPO/sim/data/robotouille/domain/robotouille.json"

echo "== fidelity: golden traces in Robotouille's env =="
"$PY" "$HERE/robotouille_replay.py" --src "$SRC" --instances-dir "$INSTANCES" --domain "$DOMAIN" \
    --check-traces "$TRACES" 2>/dev/null

if [[ "$ASYNC_CHECK" == "1" ]]; then
    echo "== fidelity: one random walk per asynchronous instance =="
    "$BIN" walk --category asynchronous --walks 1 --steps "$STEPS" --repeats 1 \
        --actions-out "$WORK/walks_async.json" >/dev/null
    "$PY" "$HERE/robotouille_replay.py" --src "$SRC" --instances-dir "$INSTANCES" --domain "$DOMAIN" \
        --walks "$WORK/walks_async.json" 2>/dev/null | grep -v '^  '
fi

echo "== Rust: seeded random walks on the synchronous instances =="
"$BIN" walk --category synchronous --walks "$WALKS" --steps "$STEPS" \
    --actions-out "$WORK/walks.json" --json-out "$WORK/rust_walk.json" | grep -v '^machine\|^load'
echo "== Rust: replay of the same walk file =="
"$BIN" replay --actions "$WORK/walks.json" --json-out "$WORK/rust_replay.json" | grep -v '^machine\|^load'

echo "== Python (Robotouille): replay of the same walk file =="
"$PY" "$HERE/robotouille_replay.py" --src "$SRC" --instances-dir "$INSTANCES" --domain "$DOMAIN" \
    --walks "$WORK/walks.json" --json-out "$WORK/python_replay.json" 2>/dev/null

echo "== ratio (Python per-step time / Rust per-step time, this session) =="
"$PY" - "$WORK/rust_replay.json" "$WORK/python_replay.json" <<'EOF'
import json, sys
rust = json.load(open(sys.argv[1]))["result"]
py = json.load(open(sys.argv[2]))["walks"]
tp, rt = rust["throughput"], rust["step_timed"]
rows = [
    ("State.step alone vs Problem::step (mean)", py["state_step"]["mean_ns"], tp["step_only_ns_per_step"]),
    ("State.step alone vs Problem::step (p50)", py["state_step"]["p50_ns"], rt["p50_ns"]),
    ("env.step (step + observation text) vs step + observation_text (mean)",
     py["env_step"]["mean_ns"], tp["step_plus_observation_ns_per_step"]),
]
for label, p, r in rows:
    print(f"{label}: Python {p/1e3:,.1f} us / Rust {r/1e3:,.3f} us = {p/r:,.0f}x")
print(f"target >= 100x per step: {'MET' if rows[0][1]/rows[0][2] >= 100 else 'NOT MET'} (State.step mean ratio)")
EOF
echo "load at end: $(cat /proc/loadavg)"
