# LoRA at CPU scale: rank-8 updates of the frozen ViT's attention (qkv).
# Delta on configs/affordance_cpu/pt_deep.yaml (same data, budget, backbone and text tower).
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/lora.yaml
model:
  init_args:
    method: lora
    method_kwargs: {rank: 8, alpha: 8.0, target_modules: [qkv]}
