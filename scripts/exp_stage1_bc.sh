#!/usr/bin/env bash
# Evidence for stage 1 on a CPU: BC with the tiny lifted ViT initialised at random vs from a
# stage-1 run on MetaWorld frames; 2 tasks x 2 seeds, 25-rollout evaluations (quickstart BC).
#   nice -n 10 bash scripts/exp_stage1_bc.sh [out_dir]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-runs/exp_stage1_bc}"
TASKS="${TASKS:-drawer-open button-press}"
SEEDS="${SEEDS:-0 1}"
PY="${PYTHON:-python3}"
mkdir -p "$OUT"
if [ ! -f "$OUT/stage1/summary.json" ]; then
  # STAGE1_ARGS: extra overrides (the 2-core run used optim.epochs=8 to fit its time budget)
  # shellcheck disable=SC2086
  $PY recipes/pretrain_mae.py 'frames.tasks=[]' run_dir="$OUT/stage1" resume=auto \
      ${STAGE1_ARGS:-} > "$OUT/stage1.log" 2>&1
fi
ENC="$OUT/stage1/checkpoints/encoder.pt"
for task in $TASKS; do
  for seed in $SEEDS; do
    for init in random stage1; do
      dir="$OUT/bc_${task}_${init}_s${seed}"
      extra=()
      if [ "$init" = stage1 ]; then extra=(policy.encoder.checkpoint="$ENC"); fi
      # BC_ARGS: extra overrides (the 2-core run used optim.epochs=2 eval.every_epochs=2)
      # shellcheck disable=SC2086
      $PY recipes/bc_metaworld.py env.task="$task" seed="$seed" run_dir="$dir" resume=auto \
          eval.videos=0 ${BC_ARGS:-} "${extra[@]}" > "$dir.log" 2>&1
    done
  done
done
# Control arm: the seed-0 random init perturbed in a random direction by exactly as much as
# stage 1 changed it (per tensor), on the first task.
CTRL="$OUT/control_perturbed_encoder.pt"
if [ ! -f "$CTRL" ]; then
  $PY - "$ENC" "$CTRL" <<'PY'
import sys, torch
from lift3d_rl.models.backbones import build_backbone, read_state_dict
from lift3d_rl.weights import FORMAT_VERSION, write_checkpoint
from lift3d_rl.training.loop import seed_everything
seed_everything(0)  # the stage-1 run's seed: the same random init
own = build_backbone("tiny", keep_patch_embed=True).state_dict()
stage1, g, out = read_state_dict(sys.argv[1]), torch.Generator().manual_seed(12345), {}
for k, v in own.items():
    delta = stage1[k] - v
    if delta.norm() > 0:
        noise = torch.randn(v.shape, generator=g)
        out[k] = v + noise * (delta.norm() / noise.norm())
    else:
        out[k] = v.clone()
write_checkpoint({"format_version": FORMAT_VERSION, "model": out, "meta": {}}, sys.argv[2])
PY
fi
first="${TASKS%% *}"
for seed in $SEEDS; do
  dir="$OUT/bc_${first}_control_s${seed}"
  # shellcheck disable=SC2086
  $PY recipes/bc_metaworld.py env.task="$first" seed="$seed" run_dir="$dir" resume=auto \
      eval.videos=0 ${BC_ARGS:-} policy.encoder.checkpoint="$CTRL" > "$dir.log" 2>&1
done
$PY - "$OUT" <<'PY'
import json, sys, pathlib
out = pathlib.Path(sys.argv[1])
s1 = json.loads((out / "stage1" / "summary.json").read_text())
print(f"stage 1: {s1['train_frames']} frames, val loss {s1['best_val_loss']:.4f}, "
      f"{s1['wall_time_s']:.0f} s")
for p in sorted(out.glob("bc_*/summary.json")):
    s = json.loads(p.read_text())
    print(f"{p.parent.name:40s} best {s['best_success_rate']:.2f} (epoch {s['best_epoch']}) "
          f"last {s['last_success_rate']:.2f}  {s['wall_time_s']:.0f} s")
PY
