#!/usr/bin/env bash
# Packs the finished runs of a sweep directory into one .tar.xz: what `esrl reproduce
# --report-only`, `esrl sweep collect` and `esrl sweep status` read (each run's config.toml,
# final and best-window policies and their checks, training intensity, the sweep's state
# records), and what an audit needs besides: every run's per-episode record
# (metrics-audit.csv: metrics.csv's start cell, steps, return and outcome, compressed with the
# rest), its stages/ folder (per stage: E per region, the new distribution, EPR's replay
# shares; the summary) and, for a baseline, the evaluations of its policy snapshots that
# `esrl reproduce` made for the learning curves (baseline-curve.csv). Checkpoints are left out. Unpacked at the same path, the sweep
# continues where it stopped: finished runs stay done, the others train from the start.
#
#
# Archives are written once and never rewritten (a rewritten archive counts again against a
# submission's size): runs already packed in EARLIER archives are left out, so the archive of
# a later stop holds only the runs finished since; restore them all, oldest first. A run counts
# as packed when an earlier archive holds a run of the same name in a sweep of the same name
# (`.../SWEEP/.sweep/state/RUN.json`), wherever that sweep lay: a reproduce directory that
# copied in runs of another (with their records) leaves them to that one's archives.
#
#   scripts/archive_sweep.sh SWEEP_DIR OUT.tar.xz [EARLIER.tar.xz ...]
#   tar -xJf OUT.tar.xz -C /        # restores SWEEP_DIR (absolute paths are kept)
set -euo pipefail
if [ $# -lt 2 ]; then
  echo "usage: $0 SWEEP_DIR OUT.tar.xz [EARLIER.tar.xz ...]" >&2
  exit 2
fi
dir=$(cd "$1" && pwd)
out=$2
shift 2
# The runs (by their state record) that earlier archives already hold.
packed=$(mktemp)
for earlier in "$@"; do
  [ -f "$earlier" ] || { echo "$0: no archive $earlier" >&2; exit 1; }
  tar -tJf "$earlier" | grep '/\.sweep/state/.*\.json$' >> "$packed" || true
done
[ -d "$dir/.sweep/state" ] || { echo "$0: $dir is not a sweep directory (no .sweep/state)" >&2; exit 1; }
list=$(mktemp)
audits=$(mktemp)
stage=$(mktemp -d)
trap 'rm -rf "$list" "$audits" "$stage" "$packed"' EXIT
n=0
for record in "$dir"/.sweep/state/*.json; do
  grep -q '"state": "done"' "$record" || continue
  name=$(basename "$record" .json)
  # A fixed-string suffix, not a pattern: run names may hold `.` or `+`.
  awk -v s="/$(basename "$dir")/.sweep/state/$name.json" \
    'substr("/" $0, length($0) + 2 - length(s)) == s { found = 1 } END { exit !found }' "$packed" && continue
  run="$dir/runs/$name"
  [ -f "$run/config.toml" ] || continue
  echo "${record#/}" >> "$list"
  # The per-episode record an audit needs (start cell, steps, return, outcome; the episode is
  # the line number), without the columns that cost most and say least: the discounted return,
  # ε (a fixed schedule), the mean loss and the wall clock. The full metrics.csv of a run takes
  # about 1.3 MB compressed, which the whole grid cannot keep in git; this one about 0.35 MB.
  # Written into a staging tree, never into the run directory (which may be in use).
  if [ -f "$run/metrics.csv" ]; then
    mkdir -p "$stage$run"
    cut -d, -f2-5,7 "$run/metrics.csv" > "$stage$run/metrics-audit.csv"
    echo "${run#/}/metrics-audit.csv" >> "$audits"
  fi
  for f in config.toml policy.safetensors policy-best.safetensors intensity.csv baseline-curve.csv; do
    [ -f "$run/$f" ] && echo "${run#/}/$f" >> "$list"
  done
  # Every check of the run (check/, check-best/, check-paper/, and checks made for a study,
  # such as the calibration's check-cp/), and a skipped check's note.
  for f in "$run"/check/results.json "$run"/check-*/results.json "$run"/check/skipped.txt; do
    [ -f "$f" ] && echo "${f#/}" >> "$list"
  done
  if [ -d "$run/stages" ]; then echo "${run#/}/stages" >> "$list"; fi
  n=$((n + 1))
done
[ "$n" -gt 0 ] || { echo "$0: no finished run in $dir that is not in an earlier archive" >&2; exit 1; }
# The sweep file beside its directory, as `esrl reproduce` lays them out (sweeps/NAME.toml).
[ -f "$dir.toml" ] && echo "${dir#/}.toml" >> "$list"
tar -cf "$out.tar.partial" -C / -T "$list"
[ -s "$audits" ] && tar -rf "$out.tar.partial" -C "$stage" -T "$audits"
xz -9 -c "$out.tar.partial" > "$out.partial"
rm -f "$out.tar.partial"
mv "$out.partial" "$out"
echo "$out: $n finished runs of $dir ($(du -h "$out" | cut -f1))"
