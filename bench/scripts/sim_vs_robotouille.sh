#!/usr/bin/env bash
# Rust simulator (pace-sim) vs Robotouille's own Python environment, same steps, same session.
#
#   bench/scripts/sim_vs_robotouille.sh
#
# Environment knobs:
#   ROBOTOUILLE_SRC   an existing Robotouille source tree to use (else: git clone
#                     https://github.com/portal-cornell/robotouille and check out c8236a2e
#                     into a temporary folder)
#   ROBOTOUILLE_GIT   no GitHub access: a local git dir holding c8236a2e (a bare mirror, or a
#                     clone's .git); its tree is exported into the temporary folder. Files whose
#                     blobs the copy lacks (e.g. a snapshot without large assets) are skipped
#                     and listed; stepping needs none of the images.
#   WALKS=1 STEPS=100 random walks per synchronous instance and their length (the Python
#                     side replays every one of them)
#   ASYNC_CHECK=0     1: also replay one walk per asynchronous instance and compare the final
#                     observations (fidelity only; slow in Python on the big goal disjunctions)
#   KEEP=0            1: keep the temporary folder (venv, walk files, JSON results)
#   JSON_OUT          write one JSON with everything (machine, load, source commit, STUBS,
#                     versions, fidelity, raw Rust and Python results, ratios) to this file
#   CARGO_TARGET_DIR  where cargo builds sim_bench (default: the workspace's target/)
#   PYTHON=python3    interpreter used to create the venv
#
# Nothing of Robotouille is copied into this repository: the source tree and the venv live in
# a temporary folder. The real tree's robotouille/__init__.py imports the simulator, the LLM
# agents, its own pddlgym and the video recorder; the replay script replaces every module of
# that chain that is not installed (pygame, cv2, openai, google.generativeai, matplotlib,
# imageio, skimage, ...) by an inert STUB and prints which ones it stubbed. The venv gets what
# the import chain really needs: gym (gym.Env / gym.spaces.Text) and omegaconf
# (robotouille_simulator.py imports omegaconf.DictConfig) at the tree's pinned versions, and
# numpy < 2.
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

DATE_UTC="$(date -u +%Y-%m-%dT%H:%M:%SZ)"
LOAD_START="$(cat /proc/loadavg)"
echo "== machine =="
echo "date (UTC): $DATE_UTC"
echo "kernel: $(uname -r)"
echo "cores: $(nproc) | CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')"
echo "load: $LOAD_START"

echo "== Robotouille source =="
if [[ -n "${ROBOTOUILLE_SRC:-}" ]]; then
    SRC="$(cd "$ROBOTOUILLE_SRC" && pwd)"
    FULL="unknown (not a git checkout)"
    [[ -e "$SRC/.git" ]] && FULL="$(git -C "$SRC" rev-parse HEAD)"
    echo "using ROBOTOUILLE_SRC=$SRC (commit: $FULL)"
elif [[ -n "${ROBOTOUILLE_GIT:-}" ]]; then
    SRC="$WORK/robotouille"
    mkdir -p "$SRC"
    FULL="$(git --git-dir="$ROBOTOUILLE_GIT" rev-parse --verify "$UPSTREAM_COMMIT^{commit}")"
    skipped=0
    while IFS= read -r -d '' entry; do
        meta="${entry%%$'\t'*}" path="${entry#*$'\t'}"
        read -r _mode type sha <<<"$meta"
        [[ "$type" == "blob" ]] || continue
        mkdir -p "$SRC/$(dirname "$path")"
        if ! git --git-dir="$ROBOTOUILLE_GIT" cat-file blob "$sha" >"$SRC/$path" 2>/dev/null; then
            rm -f "$SRC/$path"
            echo "  not in this copy, skipped: $path"
            skipped=$((skipped + 1))
        fi
    done < <(git --git-dir="$ROBOTOUILLE_GIT" ls-tree -r -z "$FULL")
    echo "exported $ROBOTOUILLE_GIT @ $FULL ($skipped files skipped)"
else
    SRC="$WORK/robotouille"
    git clone --quiet https://github.com/portal-cornell/robotouille "$SRC"
    git -C "$SRC" -c advice.detachedHead=false checkout --quiet "$UPSTREAM_COMMIT"
    FULL="$(git -C "$SRC" rev-parse HEAD)"
    echo "cloned portal-cornell/robotouille @ $FULL"
fi

echo "== venv =="
"$PYTHON" -m venv "$WORK/venv"
"$WORK/venv/bin/pip" install --quiet --disable-pip-version-check "gym==0.26.2" "numpy<2" "omegaconf==2.3.0"
PY="$WORK/venv/bin/python"
"$PY" -c 'import sys, gym, numpy, omegaconf; print("python", sys.version.split()[0], "| gym", gym.__version__, "| numpy", numpy.__version__, "| omegaconf", omegaconf.__version__)' 2>/dev/null

echo "== build sim_bench (release) =="
(cd "$REPO" && cargo build --release --quiet -p pace-bench --bin sim_bench)
BIN="${CARGO_TARGET_DIR:-$REPO/target}/release/sim_bench"

INSTANCES="$REPO/sim/data/robotouille/instances"
TRACES="$REPO/sim/tests/fixtures/traces"
DOMAIN="$REPO/sim/data/robotouille/domain/robotouille.json"

echo "== fidelity: golden traces in Robotouille's env =="
"$PY" "$HERE/robotouille_replay.py" --src "$SRC" --instances-dir "$INSTANCES" --domain "$DOMAIN" \
    --check-traces "$TRACES" --json-out "$WORK/python_traces.json" 2>/dev/null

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
LOAD_END="$(cat /proc/loadavg)"
export DATE_UTC LOAD_START LOAD_END FULL SRC WALKS STEPS
"$PY" - "$WORK" "${JSON_OUT:-}" <<'EOF'
import json, os, sys
work, json_out = sys.argv[1], sys.argv[2]
load = lambda name: json.load(open(os.path.join(work, name)))
rust_replay, python_replay = load("rust_replay.json"), load("python_replay.json")
python_traces = load("python_traces.json")
rust = rust_replay["result"]
py = python_replay["walks"]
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
if json_out:
    env = os.environ
    doc = {
        "bench": "sim_vs_robotouille",
        "date": env["DATE_UTC"],
        "machine": rust_replay["machine"],
        "load": {"start": env["LOAD_START"], "end": env["LOAD_END"]},
        "config": {"walks_per_instance": int(env["WALKS"]), "steps": int(env["STEPS"]),
                   "category": "synchronous"},
        "robotouille": {"src": env["SRC"], "commit": env["FULL"],
                        "stubbed_modules": python_replay["stubbed_modules"]},
        "versions": {"python": python_replay["python"], **python_replay["versions"]},
        "fidelity": {"golden_traces": python_traces["golden_traces"],
                     "walks": py["walks"], "walk_steps": py["steps"],
                     "final_observation_mismatches": py["final_observation_mismatches"],
                     "stub_calls_after_import": sorted(set(python_traces["stub_calls_after_import"])
                                                       | set(python_replay["stub_calls_after_import"]))},
        "ratios": [{"measure": label, "python_ns": p, "rust_ns": r, "ratio": p / r} for label, p, r in rows],
        "rust_walk": load("rust_walk.json"),
        "rust_replay": rust_replay,
        "python_replay": python_replay,
    }
    with open(json_out, "w") as f:
        json.dump(doc, f, indent=1)
    print(f"results written to {json_out}")
EOF
echo "load at end: $LOAD_END"
