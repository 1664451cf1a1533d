# Shallow prompt tuning at CPU scale: the first text layer's tokens prompt ViT layer 1 once.
# Delta on configs/affordance_cpu/pt_deep.yaml (same data, budget, backbone and text tower).
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/pt_shallow.yaml
model:
  init_args:
    method: pt_shallow
    method_kwargs: {depth: null, location: bottom}
