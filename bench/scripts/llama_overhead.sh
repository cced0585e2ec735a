#!/usr/bin/env bash
# Gap misses per step against a real llama-server on CPU, with the paper's fixed 0.2 s
# per-request overhead ("before") and with the bridge's live overhead estimate ("after"),
# same task, seed and server, one after the other in this session.
#
#   bench/scripts/llama_overhead.sh [TASK] [SEED]
#
# Needs the llama-server and model that tests/run-all.sh provisions (PACE_LLAMA_CACHE or
# .cache/llama). THREADS=1 (llama-server threads), SCALE=1 (time scale), OUT=DIR (keep the
# summaries, traces and the result lines there), CONSTRAIN=1 (both methods set
# `constrain_answers = true`: every answer is one of the valid actions, so a gap is the
# budget's or the server's, not an invalid answer's), ORDER="after before" (run order; the
# server and its prompt cache are shared by both runs).
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
TASK="${1:-synchronous/0_cheese_sandwich}"
SEED="${2:-42}"
THREADS="${THREADS:-1}"
SCALE="${SCALE:-1}"
CONSTRAIN="${CONSTRAIN:-0}"
ORDER="${ORDER:-before after}"
CACHE="${PACE_LLAMA_CACHE:-$REPO/.cache/llama}"
SERVER="$CACHE/bin/llama-server"
MODEL="$CACHE/models/SmolLM2-135M-Instruct.Q4_1.gguf"
[[ -x "$SERVER" && -f "$MODEL" ]] || { echo "no llama-server in $CACHE: run tests/run-all.sh once" >&2; exit 2; }

WORK="${OUT:-$(mktemp -d -t pace-llama-overhead.XXXXXX)}"
mkdir -p "$WORK"
cleanup() {
    [[ -n "${SPID:-}" ]] && kill "$SPID" 2>/dev/null
    [[ -n "${OUT:-}" ]] || rm -rf "$WORK"
}
trap cleanup EXIT

echo "== machine =="
echo "date (UTC): $(date -u +%Y-%m-%dT%H:%M:%SZ) | cores: $(nproc) | load: $(cat /proc/loadavg)"
(cd "$REPO" && cargo build --release --quiet -p pace-executive)
PACE="${CARGO_TARGET_DIR:-$REPO/target}/release/pace"

"$SERVER" -m "$MODEL" --host 127.0.0.1 --port 0 -t "$THREADS" -c 4096 >"$WORK/server.log" 2>&1 &
SPID=$!
PORT=""
for _ in $(seq 1 600); do
    PORT="$(grep -o 'listening on http://127.0.0.1:[0-9]*' "$WORK/server.log" | grep -o '[0-9]*$' || true)"
    if [[ -n "$PORT" ]] && curl -sf "http://127.0.0.1:$PORT/health" >/dev/null 2>&1; then break; fi
    sleep 0.2
done
[[ -n "$PORT" ]] || { echo "llama-server did not start:"; tail -20 "$WORK/server.log"; exit 1; }
echo "llama-server on port $PORT, $THREADS thread(s), SmolLM2-135M Q4_1"

EXTRA=""
SUFFIX=""
if [[ "$CONSTRAIN" == 1 ]]; then
    EXTRA='constrain_answers = true\n'
    SUFFIX="-constrained"
fi
printf "base = \"pace\"\nname = \"pace-fixed-overhead$SUFFIX\"\n$EXTRA[budget]\nlive_overhead = false\n" >"$WORK/before.toml"
printf "base = \"pace\"\nname = \"pace-live-overhead$SUFFIX\"\n$EXTRA" >"$WORK/after.toml"

for run in $ORDER; do
    echo "== $run =="
    LOAD="$(cut -d' ' -f1-3 /proc/loadavg)"
    "$PACE" run --task "$TASK" --seed "$SEED" --config "$WORK/$run.toml" \
        --server "http://127.0.0.1:$PORT" --dialect llamacpp --time-scale "$SCALE" \
        --trace "$WORK/$run.jsonl" --json >"$WORK/$run.json" 2>"$WORK/$run.err" || true
    python3 - "$WORK/$run.json" "$WORK/$run.jsonl" "$run" "$TASK" "$SEED" "$LOAD" "$(cut -d' ' -f1-3 /proc/loadavg)" <<'PY'
import json, sys, collections
s = json.load(open(sys.argv[1]))
recs = [json.loads(l) for l in open(sys.argv[2])]
steps = s["records"]
gaps = [r for r in steps if r["gap_cause"] is not None]
causes = collections.Counter(r["gap_cause"] for r in gaps)
grants = [r for r in recs if r["kind"] == "grant" and r["reason"] != "stop"]
over = sorted(g["overhead_s"] for g in grants)
answers = [r for r in recs if r["kind"] in ("proposal", "rejected")]
waits = sorted(r["first_token_wait_s"] for r in answers if r["first_token_wait_s"] > 0)
# A thought the deadline cut before its first token: the budget left no room for prefill.
unstarted = [r for r in answers if r["tokens"] == 0 and r["stop_reason"] in ("deadline_cut", "hard_budget")]
# Steps whose first answer was valid: their gaps are the budget's, not the model's.
clean = [r for r in steps if r["step"] > 0 and r["rejected"] == 0]
pct = lambda v, p: v[min(len(v) - 1, int(p * len(v)))] if v else None
out = {
    "run": sys.argv[3], "method": s["method"], "task": sys.argv[4], "seed": int(sys.argv[5]),
    "load_start": sys.argv[6], "load_end": sys.argv[7],
    "end": s["end"], "steps": s["steps"], "invalid": s["invalid"],
    "gap_misses": len(gaps), "gap_misses_per_step": round(len(gaps) / max(1, s["steps"]), 3),
    "gap_s_total": round(sum(r["gap_s"] for r in steps), 2), "causes": dict(causes),
    "thoughts": len(answers), "rejected": sum(1 for r in answers if r["kind"] == "rejected"),
    "cut_before_first_token": len(unstarted),
    "steps_valid_first_try": len(clean),
    "their_gap_misses": sum(1 for r in clean if r["gap_cause"] is not None),
    "first_token_wait_s": {"p50": pct(waits, 0.5), "p90": pct(waits, 0.9), "max": waits[-1] if waits else None},
    "overhead_s": {"p50": pct(over, 0.5), "max": over[-1] if over else None},
    "pipeline_s": s.get("pipeline_measured_s"),
}
print(json.dumps(out))
PY
done
echo "load at end: $(cat /proc/loadavg)"
