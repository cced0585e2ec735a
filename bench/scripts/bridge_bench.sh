#!/usr/bin/env bash
# Runs the llm-bridge benchmarks and prints one JSON line each (see bench/BRIDGE.md).
#   bench/scripts/bridge_bench.sh            # all, incl. the Python peer and llama-server
#   SKIP_LLAMA=1 bench/scripts/bridge_bench.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
echo "# $(date -u +%FT%TZ) kernel $(uname -r), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
cargo build --release -q -p pace-bench --bin bridge_parse --bin bridge_overhead --bin bridge_cut --bin bridge_llama_cut
BIN="${CARGO_TARGET_DIR:-target}/release"

# The Python openai client as a peer, in a venv under the git-ignored cache.
VENV=.cache/bench-venv
if [[ ! -x "$VENV/bin/python" ]]; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet openai
fi

"$BIN/bridge_parse"
"$BIN/bridge_overhead" 20000 7 --python "$VENV/bin/python" bench/scripts/bridge_python_peer.py
"$BIN/bridge_cut" 1000
if [[ -z "${SKIP_LLAMA:-}" ]]; then
    llm-bridge/tests/real-server/provision.sh >/dev/null
    "$BIN/bridge_llama_cut" 10
fi
