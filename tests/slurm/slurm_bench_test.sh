#!/usr/bin/env bash
# A small bench through a real Slurm cluster (scripts/slurm/local-cluster.sh)
# as a 4-task job array with a dependent merge job; the merged CSV must
# equal the same bench run in one process, row for row (every column but
# the wall times). Then the merge's refusals: a shard of another run, and a
# missing shard. Then the weight sweep and the alignment ablation as 2-task
# arrays against their one-process runs.
#
#   tests/slurm/slurm_bench_test.sh OANBV_BINARY WORK_DIR
#
# Without root or Slurm's packages it fails under CI (CI=true) and prints
# SKIPPED elsewhere.
set -euo pipefail
OANBV="$1"
WORK="$2"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
missing=""
for t in munged slurmctld slurmd sbatch; do command -v "$t" >/dev/null || missing+=" $t"; done
[[ "$(id -u)" == 0 ]] || missing+=" (root)"
if [[ -n "$missing" ]]; then
  if [[ "${CI:-}" == "true" ]]; then
    echo "slurm test cannot run, missing:$missing (scripts/setup.sh installs slurmctld slurmd slurm-client munge)" >&2
    exit 1
  fi
  echo "SKIPPED: missing$missing"
  exit 0
fi
rm -rf "$WORK"
mkdir -p "$WORK"
CLUSTER="$WORK/cluster"
trap '"$ROOT/scripts/slurm/local-cluster.sh" stop "$CLUSTER" >/dev/null 2>&1 || true' EXIT
"$ROOT/scripts/slurm/local-cluster.sh" start "$CLUSTER"
export SLURM_CONF="$CLUSTER/slurm.conf"

BENCH=(--iterations 1 --families outdoor)
OANBV="$OANBV" "$ROOT/scripts/slurm/submit.sh" bench --out "$WORK/array" --trials 8 --shards 4 --mem 600M \
  -- "${BENCH[@]}"
read -r _ ARRAY_JOB < <(grep '^array' "$WORK/array/jobs")
read -r _ MERGE_JOB < <(grep '^merge' "$WORK/array/jobs")
# Meanwhile, the same bench in one process.
"$OANBV" bench --out "$WORK/single" --trials 8 --quiet "${BENCH[@]}" >/dev/null

# Wait for the merge job to leave the queue (at most 10 minutes).
for _ in $(seq 1 600); do
  if ! squeue -h -j "$ARRAY_JOB,$MERGE_JOB" 2>/dev/null | grep -q .; then break; fi
  sleep 1
done
if squeue -h -j "$ARRAY_JOB,$MERGE_JOB" 2>/dev/null | grep -q .; then
  echo "FAIL: the jobs are still queued after 10 minutes" >&2
  squeue >&2
  exit 1
fi
MERGED="$WORK/array/merged/bench.csv"
if [[ ! -f "$MERGED" ]]; then
  echo "FAIL: the merge job wrote no $MERGED" >&2
  tail -n 20 "$WORK"/array/logs/*.out >&2 || true
  exit 1
fi

# Rows without the wall-time columns, sorted.
strip() {
  awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) keep[i] = ($i !~ /^seconds/); next }
           { line = ""; for (i = 1; i <= NF; i++) if (keep[i]) line = line $i ","; print line }' "$1" | sort
}
N_ARRAY=$(($(wc -l < "$MERGED") - 1))
N_SINGLE=$(($(wc -l < "$WORK/single/bench.csv") - 1))
if ! diff <(strip "$MERGED") <(strip "$WORK/single/bench.csv") > "$WORK/diff.txt"; then
  echo "FAIL: the merged array CSV ($N_ARRAY rows) differs from the one-process run ($N_SINGLE rows):" >&2
  head -n 20 "$WORK/diff.txt" >&2
  exit 1
fi
[[ "$N_ARRAY" -gt 0 ]] || { echo "FAIL: no rows" >&2; exit 1; }
for i in 0 1 2 3; do
  [[ -s "$WORK/array/shard-$i/rss_kb" ]] && echo "shard $i peak RSS $(cat "$WORK/array/shard-$i/rss_kb") kB"
done

# The merge refuses a shard of another run (other options) and a missing shard.
"$OANBV" bench --out "$WORK/other" --shard 1/4 --trials 8 --quiet --iterations 1 --families outdoor --seed 5 >/dev/null
if "$OANBV" bench merge --out "$WORK/bad" "$WORK/array/shard-0" "$WORK/other" 2> "$WORK/bad.err"; then
  echo "FAIL: merged shards of two different runs" >&2
  exit 1
fi
grep -q "options.seed" "$WORK/bad.err" || { echo "FAIL: refusal does not name the option:" >&2; cat "$WORK/bad.err" >&2; exit 1; }
if "$OANBV" bench merge --out "$WORK/bad2" "$WORK/array/shard-0" "$WORK/array/shard-1" 2> "$WORK/bad2.err"; then
  echo "FAIL: merged a run with shards 2 and 3 missing" >&2
  exit 1
fi
grep -q "2, 3 of 4 are missing" "$WORK/bad2.err" || { echo "FAIL: refusal does not name the missing shards:" >&2; cat "$WORK/bad2.err" >&2; exit 1; }

# The weight sweep as a 2-task array: the merged candidates and SNR grid
# equal the one-process sweep's.
SWEEP=(--families outdoor --positions 20 --pitches 3)
OANBV="$OANBV" "$ROOT/scripts/slurm/submit.sh" sweep --out "$WORK/sweep" --trials 4 --shards 2 --mem 600M \
  -- "${SWEEP[@]}"
read -r _ S_ARRAY < <(grep '^array' "$WORK/sweep/jobs")
read -r _ S_MERGE < <(grep '^merge' "$WORK/sweep/jobs")
"$OANBV" sweep --out "$WORK/sweep_single" --trials 4 --quiet "${SWEEP[@]}" >/dev/null
for _ in $(seq 1 600); do
  if ! squeue -h -j "$S_ARRAY,$S_MERGE" 2>/dev/null | grep -q .; then break; fi
  sleep 1
done
for f in sweep_candidates.csv sweep_grid.csv; do
  if ! cmp -s "$WORK/sweep/merged/$f" "$WORK/sweep_single/$f"; then
    echo "FAIL: the merged sweep's $f differs from the one-process sweep's" >&2
    tail -n 20 "$WORK"/sweep/logs/*.out >&2 || true
    exit 1
  fi
done

# The alignment ablation as a 2-task array: the merged rows equal the
# one-process run's (all but the two AlignMesh wall-time columns).
ALIGN=(--width 320 --height 240)
OANBV="$OANBV" "$ROOT/scripts/slurm/submit.sh" align --out "$WORK/align" --trials 4 --shards 2 --mem 600M \
  -- "${ALIGN[@]}"
read -r _ A_ARRAY < <(grep '^array' "$WORK/align/jobs")
read -r _ A_MERGE < <(grep '^merge' "$WORK/align/jobs")
"$OANBV" bench align --out "$WORK/align_single" --trials 4 --quiet "${ALIGN[@]}" >/dev/null
for _ in $(seq 1 600); do
  if ! squeue -h -j "$A_ARRAY,$A_MERGE" 2>/dev/null | grep -q .; then break; fi
  sleep 1
done
no_times() { cut -d, -f1-10,13 "$1"; }
if [[ ! -f "$WORK/align/merged/alignment.csv" ]] ||
   ! diff <(no_times "$WORK/align/merged/alignment.csv") <(no_times "$WORK/align_single/alignment.csv") >/dev/null; then
  echo "FAIL: the merged alignment ablation differs from the one-process run" >&2
  tail -n 20 "$WORK"/align/logs/*.out >&2 || true
  exit 1
fi
N_ALIGN=$(($(wc -l < "$WORK/align_single/alignment.csv") - 1))

echo "PASS: $N_ARRAY bench rows from 4 array tasks equal the one-process run; mismatched and incomplete merges refused; the 2-task sweep equals the one-process sweep; the 2-task alignment ablation ($N_ALIGN rows) equals the one-process run"
