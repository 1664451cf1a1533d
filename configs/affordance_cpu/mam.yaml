# MAM adapter at CPU scale: attention prefixes and a scaled parallel adapter in every ViT block.
# Delta on configs/affordance_cpu/pt_deep.yaml (same data, budget, backbone and text tower).
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/mam.yaml
model:
  init_args:
    method: mam
    method_kwargs: {prefix_length: 10, bottleneck: 128, scale: 4.0}
