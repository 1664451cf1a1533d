# MAE self-supervised pretraining of a small ViT (width 192, 6 layers, 3 heads, 16-px patches,
# 128 px) on generated ADL renders (training scenes only: the affordance split), so the CPU
# affordance configs can prompt-tune a frozen *pretrained* backbone offline. Generate the data
# first (~75 s):  python -m affordflow.sim.adl generate --scenes 1200 --out data/adl_1200_128 --seed 0 --image-size 128
#   python -m affordflow.fit --config configs/affordance_cpu/mae_pretrain.yaml
# Its outputs/affordance_cpu_mae_pretrain/version_N/checkpoints/last.ckpt is what the affordance
# configs take as --model.init_args.vit_checkpoint (the encoder weights are read from it).
seed_everything: 0
model:
  class_path: affordflow.pretrain.MAEPretrainModule
  init_args:
    vit_name: vit_base_patch16_224.mae  # architecture family only; weights are random
    patch_size: 16
    vit_width: 192
    vit_depth: 6
    vit_heads: 3
    decoder_width: 128
    decoder_depth: 2
    decoder_heads: 4
    mask_ratio: 0.75
    norm_pix_loss: true
    lr: 1.5e-3
    weight_decay: 0.05
    warmup_steps: 40
    max_lr_steps: 600  # cosine to zero here: keep equal to trainer.max_steps
data:
  class_path: affordflow.datamodules.adl.images.ADLImagesDataModule
  init_args:
    data_dir: data/adl_1200_128
    num_scenes: 1200
    seed: 0
    image_size: 128
    batch_size: 64
    num_workers: 0
trainer:
  max_steps: 600
  max_epochs: -1
  precision: 32
  val_check_interval: null
  check_val_every_n_epoch: 10
  log_every_n_steps: 10
