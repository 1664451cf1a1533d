# The mask-embedding decoder head (affordflow/peft/mask_embedding.py): a 1.56M-parameter U-Net
# (the network of benchmarks/affordance_cnn_bound.py) gives 32 text-blind features per pixel;
# one vector per (image, instruction), pooled from the decoder's states, reads them out into a
# map added to the patch head's. Batches of whole scenes (4 scenes x 10 tasks): the U-Net runs
# once per scene and every task of the scene supervises it. Delta on any CPU Table-1 config;
# benchmarks/affordance_table.py takes it after `--` for a tagged family of rows
# (docs/affordance.md). It sets no step count: give the lr decay with the steps, e.g.
# --trainer.max_steps=1400 --model.init_args.lr_decay_steps=1120. The method's parameters (prompts,
# text layers) train at a tenth of the decoder's lr: PT-deep 5.93 and 5.98 px held-out centre error
# in two runs, against 7.31 and 8.74 with one lr (method_lr_scale: 1.0).
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/mask_embedding.yaml
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/decoder_only.yaml --config configs/affordance_cpu/mask_embedding.yaml
model:
  init_args:
    decoder_upsample: mask_embedding
    lr: 1.0e-3
    method_lr_scale: 0.1
data:
  init_args:
    batch_size: 40
    group_tasks_by_scene: true
