# Houlsby-adapter baseline: two residual MLP adapters in every frozen ViT block (after attention
# and after the MLP); the text layers train as in PT-deep, their last tokens prepended before ViT layer 1.
#
# Real size: timm vit_base_patch16_224.mae + open_clip ViT-B-16 text ('openai' weights),
# 224x224, batch 256, AdamW 1.5e-4 with warmup and step decay. Weights download from the
# Hugging Face hub; offline, pass local files instead:
#   --model.init_args.vit_checkpoint=/path/mae_pretrain_vit_base.pth
#   --model.init_args.text_checkpoint=/path/open_clip_ViT-B-16.bin
# Supervised ImageNet-21k backbone instead of MAE: --model.init_args.vit_name=vit_base_patch16_224.augreg_in21k
# CPU smoke size: --model.init_args.model_size=tiny --model.init_args.pretrained=false
#   --data.init_args.image_size=64 --data.init_args.batch_size=4
#   --data.init_args.num_scenes=2 --data.init_args.num_workers=0
#   python -m affordflow.fit --config configs/adl_affordance_adapter.yaml
seed_everything: 0
model:
  class_path: affordflow.peft.AffordanceModule
  init_args:
    method: adapter
    method_kwargs: {bottleneck: 64}
    model_size: base
    pretrained: true
    vit_name: vit_base_patch16_224.mae
    text_name: ViT-B-16
    text_pretrained_tag: openai
    decoder_memory: all  # 'image' = decoder reads image tokens only (ablation)
    lr: 1.5e-4
    weight_decay: 0.05
    warmup_steps: 50
    lr_decay_steps: 500
    lr_decay_gamma: 0.1
    centre_error_per_batch: 32
data:
  class_path: affordflow.datamodules.adl.ADLAffordanceDataModule
  init_args:
    data_dir: null  # null = the embedded generated default
    image_size: 224
    batch_size: 256
    num_workers: 2
trainer:
  max_epochs: 100
  precision: bf16-mixed  # CPU: ~1.9x faster forward, 2.45x faster PT-deep training step than fp32 (benchmarks/affordance.py)
  check_val_every_n_epoch: 5
  log_every_n_steps: 5
  callbacks:
    - class_path: affordflow.callbacks.heatmaps.AffordanceHeatmapCallback
      init_args: {num_images: 4, every_n_epochs: 5}
