#!/usr/bin/env bash
# The machine-limit peers of the soak and jitter tests: cyclictest (rt-tests) and
# stress-ng, from Debian's apt when missing (idempotent).
set -euo pipefail
missing=()
command -v cyclictest >/dev/null || missing+=(rt-tests)
command -v stress-ng >/dev/null || missing+=(stress-ng)
if ((${#missing[@]} == 0)); then
    echo "cyclictest and stress-ng present"
    exit 0
fi
if [[ "$(id -u)" != 0 ]]; then
    echo "missing ${missing[*]} and not root: run apt-get install -y ${missing[*]}" >&2
    exit 1
fi
DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}" >/dev/null ||
    { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}" >/dev/null; }
echo "installed ${missing[*]}"
