# Prompt-location ablation at CPU scale: two prompted layers of the 6-layer ViT at the bottom,
# in the middle, at the top, or spread out (1-based layer numbers), on configs/affordance_cpu/pt_deep.yaml.
# Only the text layers that make prompts train (the ones below a prompted layer compute its
# input, frozen), so every location trains the same number of parameters (docs/affordance.md).
#   AFFORDFLOW_MAE_CKPT=outputs/affordance_cpu_mae_pretrain/version_0/checkpoints/last.ckpt
#   wandb sweep sweeps/prompt_location_cpu.yaml && wandb agent <sweep id>
program: affordflow/fit.py
method: grid
metric: {name: val/centre_error_px, goal: minimize}
parameters:
  model.init_args.method_kwargs:
    values:
      - '{"depth": 2, "location": "bottom"}'
      - '{"location": [3, 4]}'
      - '{"depth": 2, "location": "top"}'
      - '{"location": [2, 5]}'
command:
  - ${env}
  - python
  - -m
  - affordflow.fit
  - --config
  - configs/affordance_cpu/pt_deep.yaml
  - --model.init_args.vit_checkpoint=${envvar:AFFORDFLOW_MAE_CKPT}
  - ${args}
