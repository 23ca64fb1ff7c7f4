#!/usr/bin/env bash
# Runs `oanbv bench`, `oanbv sweep` or `oanbv bench align` as a Slurm job
# array with a dependent merge job.
#
#   scripts/slurm/submit.sh bench|sweep|align --out DIR --trials N --shards K
#       [--threads T] [--mem SIZE] [--time HH:MM:SS] [--sbatch "OPTS"]
#       [-- EXPERIMENT ARGS...]
#
# Writes DIR/array.sbatch (array task i runs `oanbv bench|sweep|bench align
# --shard i/K --out DIR/shard-i`) and DIR/merge.sbatch (`oanbv bench merge`,
# `oanbv sweep --from` or `oanbv bench align --from` of all shards into
# DIR/merged), submits the array, then the merge with
# --dependency=afterok:<array job>, and prints both job ids.
#
# Layout: DIR/shard-<i>/{bench.csv, shard.json, summary.*, rss_kb}, DIR/logs/,
# DIR/merged/{bench.csv, merge.json, summary.*}, DIR/jobs (the job ids).
#
# Resume a failed or pre-empted shard i: `sbatch --array=i DIR/array.sbatch`
# (trials already in its bench.csv are skipped), then the merge again:
# `sbatch --dependency=afterok:<that job> DIR/merge.sbatch`.
#
# Each task asks for --cpus-per-task T (default 1) and runs the bench with
# --threads $SLURM_CPUS_PER_TASK (scorers, OpenCV, llvmpipe's LP_NUM_THREADS).
# --mem defaults to 1G: one shard of the default bench peaks at 225 MB RSS
# (docs/BENCHMARKS.md, "Slurm"). $OANBV names the oanbv binary (default:
# build/bin/oanbv of this checkout); it must be reachable from the nodes.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
usage() { sed -n '2,25p' "$0" | sed 's/^# \{0,1\}//'; }
die() { echo "submit: $*" >&2; exit 2; }

EXPERIMENT="${1:-}"
[[ "$EXPERIMENT" == "-h" || "$EXPERIMENT" == "--help" ]] && { usage; exit 0; }
[[ -n "$EXPERIMENT" ]] || { usage >&2; exit 2; }
shift
case "$EXPERIMENT" in
  bench | sweep | align) ;;
  *) die "unknown experiment '$EXPERIMENT' (bench, sweep or align)" ;;
esac

OUT="" TRIALS="" SHARDS="" THREADS=1 MEM=1G TIME=12:00:00 SBATCH_OPTS="" BENCH_ARGS=()
while (($#)); do
  case "$1" in
    --out) OUT="$2"; shift 2 ;;
    --trials) TRIALS="$2"; shift 2 ;;
    --shards) SHARDS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --mem) MEM="$2"; shift 2 ;;
    --time) TIME="$2"; shift 2 ;;
    --sbatch) SBATCH_OPTS="$2"; shift 2 ;;
    --) shift; BENCH_ARGS=("$@"); break ;;
    *) die "unknown option '$1' (bench flags go after --)" ;;
  esac
done
[[ -n "$OUT" ]] || die "--out is required"
[[ "$TRIALS" =~ ^[1-9][0-9]*$ ]] || die "--trials must be a positive integer (got '${TRIALS}')"
[[ "$SHARDS" =~ ^[1-9][0-9]*$ ]] || die "--shards must be a positive integer (got '${SHARDS}')"
[[ "$THREADS" =~ ^[1-9][0-9]*$ ]] && ((THREADS <= 64)) || die "--threads must be in 1..64 (got '${THREADS}')"
command -v sbatch >/dev/null || die "sbatch not found (is this a Slurm login node? scripts/slurm/local-cluster.sh starts one here)"
OANBV="${OANBV:-$ROOT/build/bin/oanbv}"
[[ -x "$OANBV" ]] || die "no oanbv binary at $OANBV (build it, or set OANBV)"
OANBV="$(cd "$(dirname "$OANBV")" && pwd)/$(basename "$OANBV")"
mkdir -p "$OUT/logs"
OUT="$(cd "$OUT" && pwd)"
if [[ -e "$OUT/array.sbatch" ]]; then die "$OUT already holds a submission (array.sbatch); use a new --out"; fi

q() { printf '%q' "$1"; }
ARGS_Q=""
for x in "${BENCH_ARGS[@]}"; do ARGS_Q+=" $(q "$x")"; done
LAST=$((SHARDS - 1))
# The array task's and the merge's command lines per experiment. The
# sweep's and the ablation's threads follow LP_NUM_THREADS and the OpenCV
# variable set in the array script.
case "$EXPERIMENT" in
  bench) RUN_CMD="bench" THREADS_FLAG=' --threads "$n"' MERGE_CMD="bench merge" MERGE_FROM="" ;;
  sweep) RUN_CMD="sweep" THREADS_FLAG="" MERGE_CMD="sweep" MERGE_FROM=" --from" ;;
  align) RUN_CMD="bench align" THREADS_FLAG="" MERGE_CMD="bench align" MERGE_FROM=" --from" ;;
esac

cat > "$OUT/array.sbatch" <<SB
#!/usr/bin/env bash
#SBATCH --job-name=oanbv-$EXPERIMENT
#SBATCH --array=0-$LAST
#SBATCH --cpus-per-task=$THREADS
#SBATCH --mem=$MEM
#SBATCH --time=$TIME
#SBATCH --output=$OUT/logs/shard-%a.out
set -euo pipefail
i="\$SLURM_ARRAY_TASK_ID"
n="\${SLURM_CPUS_PER_TASK:-$THREADS}"
export LP_NUM_THREADS="\$n" OPENCV_FOR_THREADS_NUM="\$n" OMP_NUM_THREADS="\$n"
mkdir -p $(q "$OUT")/shard-"\$i"
run=($(q "$OANBV") $RUN_CMD --shard "\$i/$SHARDS" --out $(q "$OUT")/shard-"\$i" --trials $TRIALS$THREADS_FLAG --quiet$ARGS_Q)
if [[ -x /usr/bin/time ]]; then
  /usr/bin/time -f %M -o $(q "$OUT")/shard-"\$i"/rss_kb "\${run[@]}"
else
  "\${run[@]}"
fi
SB

cat > "$OUT/merge.sbatch" <<SB
#!/usr/bin/env bash
#SBATCH --job-name=oanbv-merge
#SBATCH --cpus-per-task=1
#SBATCH --mem=$MEM
#SBATCH --time=01:00:00
#SBATCH --output=$OUT/logs/merge.out
set -euo pipefail
shards=()
for i in \$(seq 0 $LAST); do shards+=($(q "$OUT")/shard-"\$i"); done
exec $(q "$OANBV") $MERGE_CMD --out $(q "$OUT")/merged$MERGE_FROM "\${shards[@]}"
SB

# shellcheck disable=SC2086
ARRAY_JOB="$(sbatch --parsable $SBATCH_OPTS "$OUT/array.sbatch")"
ARRAY_JOB="${ARRAY_JOB%%;*}"
# shellcheck disable=SC2086
MERGE_JOB="$(sbatch --parsable $SBATCH_OPTS --dependency=afterok:"$ARRAY_JOB" "$OUT/merge.sbatch")"
MERGE_JOB="${MERGE_JOB%%;*}"
printf 'array %s\nmerge %s\n' "$ARRAY_JOB" "$MERGE_JOB" > "$OUT/jobs"
echo "submitted: array job $ARRAY_JOB ($SHARDS tasks, $THREADS CPU each, $MEM), merge job $MERGE_JOB (after the array succeeds)"
echo "outputs: $OUT/shard-*/, merged into $OUT/merged/; logs in $OUT/logs/"
