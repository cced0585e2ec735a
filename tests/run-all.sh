#!/usr/bin/env bash
# The whole test suite: provisions what the real-part tests need, then runs every test
# in the workspace. This is the README's test command; `.ci/run` calls it.
set -euo pipefail
cd "$(dirname "$0")/.."

# Real parts that need provisioning register a script here (idempotent, cached).
for provision in llm-bridge/tests/real-server/provision.sh tests/provision-peer.sh; do
    if [[ -x "$provision" ]]; then
        echo "==> provisioning: $provision"
        "$provision"
    fi
done

echo "==> cargo test --workspace"
cargo test --workspace --all-targets
cargo test --workspace --doc
