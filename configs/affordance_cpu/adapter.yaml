# Houlsby adapters at CPU scale: two in every frozen ViT block (after attention and after the MLP);
# the text layers train, as in PT-deep (see docs/affordance.md).
# Delta on configs/affordance_cpu/pt_deep.yaml (same data, budget, backbone and text tower).
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/adapter.yaml
model:
  init_args:
    method: adapter
    method_kwargs: {bottleneck: 32}
