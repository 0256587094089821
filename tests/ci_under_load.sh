#!/usr/bin/env bash
# CI as a shared machine runs it (issue 12): N fresh clones of one commit, each running
# .ci/run (`make test`), or `make TARGET` (`hil`), one after the other, with two CPU-bound
# processes beside all of them.
# Prints one line per run (exit status, minutes) and exits 1 if any run failed or took over
# the 20-minute limit. Each run's log is kept in the folder; its clone (with its venv, about
# 4.6 GB) is removed once the run ended, so five runs do not fill the disk.
#
#   bash tests/ci_under_load.sh [RUNS (5)] [REV (HEAD)] [FOLDER (/tmp/crawlerd-ci-load)] [TARGET]
set -uo pipefail

RUNS=${1:-5}
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
REV=$(git -C "$REPO" rev-parse "${2:-HEAD}")
FOLDER=${3:-/tmp/crawlerd-ci-load}
TARGET=${4:-}
LIMIT_S=1200

mkdir -p "$FOLDER"
( while :; do :; done ) & BUSY1=$!
( while :; do :; done ) & BUSY2=$!
trap 'kill $BUSY1 $BUSY2 2>/dev/null' EXIT

failed=0
for i in $(seq 1 "$RUNS"); do
    clone=$FOLDER/run$i
    rm -rf "$clone"
    git clone -q "$REPO" "$clone" && git -C "$clone" checkout -q "$REV"
    start=$(date +%s)
    if [[ -n $TARGET ]]; then
        (cd "$clone" && CI=true make "$TARGET" >"$FOLDER/run$i.log" 2>&1)
    else
        (cd "$clone" && CI=true bash .ci/run >"$FOLDER/run$i.log" 2>&1)
    fi
    status=$?
    took=$(( $(date +%s) - start ))
    rm -rf "$clone"
    verdict=ok
    if (( status != 0 )); then verdict=FAILED; failed=1; fi
    if (( took > LIMIT_S )); then verdict="$verdict, OVER ${LIMIT_S} s"; failed=1; fi
    printf 'run %d of %d at %s: exit %d in %d min %02d s (%s); load %s; log %s\n' \
        "$i" "$RUNS" "${REV:0:7}" "$status" $((took / 60)) $((took % 60)) "$verdict" \
        "$(cut -d' ' -f1-3 /proc/loadavg)" "$FOLDER/run$i.log"
done
exit $failed
