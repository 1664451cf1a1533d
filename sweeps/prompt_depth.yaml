# Prompt-depth ablation of deep prompt tuning: how many ViT layers receive text prompts
# (counted from the bottom). Usage:
#   wandb sweep sweeps/prompt_depth.yaml && wandb agent <sweep id>
# Each run is `python -m affordflow.fit --config configs/adl_affordance_pt_deep.yaml
# --model.init_args.method_kwargs=<value>`; the value is parsed as YAML/JSON.
program: affordflow/fit.py
method: grid
metric: {name: val/heatmap_mse, goal: minimize}
parameters:
  model.init_args.method_kwargs:
    values:
      - '{"depth": 1, "location": "bottom"}'
      - '{"depth": 2, "location": "bottom"}'
      - '{"depth": 4, "location": "bottom"}'
      - '{"depth": 6, "location": "bottom"}'
      - '{"depth": 8, "location": "bottom"}'
      - '{"depth": 10, "location": "bottom"}'
      - '{"depth": 12, "location": "bottom"}'
command:
  - ${env}
  - python
  - -m
  - affordflow.fit
  - --config
  - configs/adl_affordance_pt_deep.yaml
  - ${args}
