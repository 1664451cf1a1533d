# Cross-attention fusion at CPU scale: ViT layer i attends to text layer i.
# Delta on configs/affordance_cpu/pt_deep.yaml (same data, budget, backbone and text tower).
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/xattn.yaml
model:
  init_args:
    method: xattn
    method_kwargs: {depth: null, location: bottom}
