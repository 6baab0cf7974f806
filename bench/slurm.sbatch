#!/usr/bin/env bash
# A Slurm array over the shards of a bench plan: task I of N runs shard I/N (taken from
# SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_COUNT), all writing into one shared output directory, one
# results-I-of-N.jsonl each. A task that dies is resubmitted as is: --resume skips what it wrote.
#
#   sbatch --array=0-7 bench/slurm.sbatch                      # table1, 8 shards
#   PLAN=bench/table5.toml OUT=/shared/out/table5 sbatch --array=0-3 bench/slurm.sbatch
#   instructnav bench report /shared/out/table1 --out /shared/out/table1/report   # when all are done
#
# For the models at scale, point the plan's backends at vLLM or llama.cpp servers
# (config/backends/llama-server.toml: kind = "remote", base_url = "http://HOST:8080/v1",
# max_concurrency = the server's parallel slots) instead of loading a local model per task.
#SBATCH --job-name=instructnav-bench
#SBATCH --array=0-7
#SBATCH --cpus-per-task=8
#SBATCH --mem=16G
#SBATCH --time=08:00:00
#SBATCH --output=instructnav-bench-%A_%a.log
set -euo pipefail
PLAN=${PLAN:-bench/table1.toml}
OUT=${OUT:-out/$(basename "$PLAN" .toml)}
INSTRUCTNAV=${INSTRUCTNAV:-instructnav}
exec "$INSTRUCTNAV" bench run --plan "$PLAN" --out "$OUT" --jobs "${SLURM_CPUS_PER_TASK:-$(nproc)}" --resume
