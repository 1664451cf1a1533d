# PT-deep with a decoder that reads image tokens only (the decoder-memory ablation).
# Delta on configs/affordance_cpu/pt_deep.yaml (same data, budget, backbone and text tower).
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/decoder_image_tokens.yaml
model:
  init_args:
    decoder_memory: image
