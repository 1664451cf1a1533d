# Decoder-only baseline at CPU scale: frozen ViT, frozen text tower; projection and decoder train.
# Delta on configs/affordance_cpu/pt_deep.yaml (same data, budget, backbone and text tower).
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/decoder_only.yaml
model:
  init_args:
    method: decoder_only
    method_kwargs: {}
