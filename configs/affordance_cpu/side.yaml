# Side network at CPU scale: trainable text layers beside the frozen ViT, read by the decoder.
# Delta on configs/affordance_cpu/pt_deep.yaml (same data, budget, backbone and text tower).
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/side.yaml
model:
  init_args:
    method: side
    method_kwargs: {}
