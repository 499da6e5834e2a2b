#!/usr/bin/env bash
# The GPU device check in one command: about 10 minutes on one H100.
#
#   bash benchmarks/device_check.sh             # on the GPU machine
#   bash benchmarks/device_check.sh --reduced   # the same code paths CPU-sized (any machine)
#
# Prints, side by side (benchmarks/bench_gpu.py):
#   modes     the paper policy's BC step (ViT-B/32 + LoRA, batch 16): samples/s and peak
#             memory in eager fp32/bf16, compile, CUDA graphs (fp32, bf16), with and
#             without the tokenisation cache
#   protocol  a 2-epoch paper-protocol run (demo collection, epoch, evaluation times)
#             extrapolated to 100 epochs and 10 evaluations
#   eval      evaluation env steps/s with 1, 2, 4, 8 and 16 ParallelEnv workers
# Extra arguments go to bench_gpu.py (e.g. --data-root, --steps).
set -euo pipefail
cd "$(dirname "$0")"
args=()
if [[ "${1:-}" == "--reduced" ]]; then
  args+=(--reduced --workers 1,2 --steps "${STEPS:-3}")
  shift
else
  args+=(--workers 1,2,4,8,16 --steps "${STEPS:-10}")
fi
start=$(date +%s)
python3 bench_gpu.py "${args[@]}" --only modes,protocol,eval --data-root "${DATA_ROOT:-../data/demos}" "$@"
echo "device check: $(( $(date +%s) - start )) s"
