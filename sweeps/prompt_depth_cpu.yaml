# Prompt-depth ablation at CPU scale: PT-deep on configs/affordance_cpu/pt_deep.yaml (6-layer
# ViT pretrained with configs/affordance_cpu/mae_pretrain.yaml), prompts in the bottom 1..6 layers.
#   AFFORDFLOW_MAE_CKPT=outputs/affordance_cpu_mae_pretrain/version_0/checkpoints/last.ckpt
#   wandb sweep sweeps/prompt_depth_cpu.yaml && wandb agent <sweep id>
# Without a wandb server: python benchmarks/sweep_grid.py sweeps/prompt_depth_cpu.yaml runs the same
# commands (built as the agent does, tested in tests/test_sweeps.py) and plots the curve.
program: affordflow/fit.py
method: grid
metric: {name: val/centre_error_px, goal: minimize}
parameters:
  model.init_args.method_kwargs:
    values:
      - '{"depth": 1, "location": "bottom"}'
      - '{"depth": 2, "location": "bottom"}'
      - '{"depth": 3, "location": "bottom"}'
      - '{"depth": 4, "location": "bottom"}'
      - '{"depth": 6, "location": "bottom"}'
command:
  - ${env}
  - python
  - -m
  - affordflow.fit
  - --config
  - configs/affordance_cpu/pt_deep.yaml
  - --model.init_args.vit_checkpoint=${envvar:AFFORDFLOW_MAE_CKPT}
  - ${args}
