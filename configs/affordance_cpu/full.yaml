# Full fine-tuning at CPU scale: PT-deep's wiring with the ViT and every text weight trained.
# Delta on configs/affordance_cpu/pt_deep.yaml (same data, budget, backbone and text tower).
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/full.yaml
model:
  init_args:
    method: full
    method_kwargs: {}
