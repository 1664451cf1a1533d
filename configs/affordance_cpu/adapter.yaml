# Bottleneck adapters at CPU scale: one after every frozen ViT and text block (see docs/affordance.md).
# Delta on configs/affordance_cpu/pt_deep.yaml (same data, budget, backbone and text tower).
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/adapter.yaml
model:
  init_args:
    method: adapter
    method_kwargs: {bottleneck: 32}
