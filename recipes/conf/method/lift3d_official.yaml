# @package _global_
# Lift3D with the official stage-1 encoder (CLIP ViT-B/32 after the authors' MAE-style
# pretraining on point clouds): lift3d_clip_base.pth + ViT-B-32.pt from the hub repo
# jiayueru/Lift3d, converted to timm's layout (no ln_pre; stage-1 LoRA merged), then a fresh
# LoRA for imitation learning. A local copy: policy.encoder.checkpoint=/path/to/lift3d_clip_base.pth
# (ViT-B-32.pt next to it, else from the hub). Their Point-PN tokenizer is not used.
# Its PEs are lifted with the official 6 perspective views (policy.encoder.lifting=auto
# resolves to official for this backbone; lifting=position|mirror to compare).
policy:
  encoder:
    name: lift3d
    backbone: lift3d_official_clip
    pretrained: true
    update: lora
    class_token: copy         # the checkpoint's own cls_token / cls_pos, trained in stage 2
