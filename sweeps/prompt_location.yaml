# Prompt-location ablation of deep prompt tuning: the same number of prompted layers (4)
# at the bottom, in the middle, or at the top of the ViT, and every-other-layer. Usage:
#   wandb sweep sweeps/prompt_location.yaml && wandb agent <sweep id>
# Explicit lists are 1-based ViT layer numbers. Only the text layers that make prompts train,
# so every location trains the same number of parameters.
program: affordflow/fit.py
method: grid
metric: {name: val/heatmap_mse, goal: minimize}
parameters:
  model.init_args.method_kwargs:
    values:
      - '{"depth": 4, "location": "bottom"}'
      - '{"location": [5, 6, 7, 8]}'
      - '{"depth": 4, "location": "top"}'
      - '{"location": [3, 6, 9, 12]}'
command:
  - ${env}
  - python
  - -m
  - affordflow.fit
  - --config
  - configs/adl_affordance_pt_deep.yaml
  - ${args}
