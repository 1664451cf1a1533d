# Flow matching with the transformer network instead of the U-Net (the paper's Table 2 row
# "flow (transformer)"); the same network as transformer BC, with a flow sampler.
#   python -m affordflow.fit --config configs/adl_flow.yaml --config configs/adl/flow_transformer.yaml
model:
  init_args:
    network: transformer
    network_kwargs: {n_layer: 4, n_head: 4, n_emb: 128, p_drop: 0.1}
