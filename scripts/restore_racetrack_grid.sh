#!/usr/bin/env bash
# Restores the Racetrack grid of docs/results.md (issue 24) from docs/results/ on a fresh
# machine, so that `esrl reproduce --seeds 8 --only maze,river-deadend,barto-big --jobs 1
# --out /work/runs/repro-racetrack` continues it and `--report-only` rewrites its report.
#
# The grid's directory holds runs that other directories trained first: the Maze DQN-family
# re-run (repro-dqn-maze-*.tar.xz, with its baselines' curves in repro-dqn-maze-curves.tar.xz)
# and the first DDQN runs (repro-ddqn-a2c-racetrack-1.tar.xz). Those archives restore their
# own directories; this script copies their finished runs into the grid's with their sweep
# records (a run is done for a sweep only with its record in .sweep/state), then unpacks the
# grid's own archives (repro-racetrack-*.tar.xz, the runs trained in the grid's directory;
# scripts/archive_sweep.sh left the copied runs out of them), oldest first.
#
#   scripts/restore_racetrack_grid.sh [RESULTS_DIR [ROOT]]   # defaults: docs/results and /
#
# ROOT other than / restores under it (ROOT/work/runs/...), to look at a restore without
# touching the real directories; `esrl reproduce --report-only --out ROOT/work/runs/repro-racetrack`
# then reads it there.
set -euo pipefail
results=${1:-docs/results}
root=${2:-/}
out=$root/work/runs/repro-racetrack
mkdir -p "$root"
unpack() { for a in "$@"; do [ -f "$a" ] && tar -xJf "$a" -C "$root"; done; return 0; }
# shellcheck disable=SC2046,SC2012 # archive names are ours; oldest (lowest number) first
unpack $(ls "$results"/repro-dqn-maze-[0-9]*.tar.xz | sort -V) "$results"/repro-dqn-maze-curves.tar.xz
unpack "$results"/repro-ddqn-a2c-racetrack-1.tar.xz
# Copies the done runs of sweep directory $1 into $2, each with its record.
copy_done() {
  local from=$1 to=$2
  mkdir -p "$to/runs" "$to/.sweep/state"
  for record in "$from"/.sweep/state/*.json; do
    grep -q '"state": "done"' "$record" || continue
    local name
    name=$(basename "$record" .json)
    [ -e "$to/runs/$name" ] && continue
    if ! { cp -a "$from/runs/$name" "$to/runs/" && cp -a "$record" "$to/.sweep/state/"; }; then
      echo "$0: cannot copy the done run $from/runs/$name (its record says done); restore its archive" >&2
      exit 1
    fi
  done
}
copy_done "$root/work/runs/repro-dqn-maze/sweeps/racetrack-0" "$out/sweeps/racetrack-0"
copy_done "$root/work/runs/repro-ddqn-a2c/sweeps/racetrack-1" "$out/sweeps/racetrack-1"
# The grid's three sweep files, as its reproduce wrote them (a sweep whose runs all came
# from elsewhere has no archive of its own to carry its file).
unpack "$results"/repro-racetrack-sweeps.tar.xz
# shellcheck disable=SC2012 # archive names are ours: repro-racetrack-N.tar.xz
for a in $(ls "$results"/repro-racetrack-[0-9]*.tar.xz 2>/dev/null | sort -V); do
  tar -xJf "$a" -C "$root"
done
echo "restored $out: $(ls "$out"/sweeps/*/.sweep/state/*.json 2>/dev/null | wc -l) run records"
