# The image-guided decoder head (affordflow/peft/upsample.py): each pixel's heatmap value is the
# dot product of text-blind features from a shallow conv net on the image (20k parameters) and a
# vector the decoder gives per patch, added to the patch head's map. Delta on any CPU Table-1
# config (same data, budget, backbone and text tower); benchmarks/affordance_table.py takes it
# after `--` for a tagged family of rows (docs/affordance.md).
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/image_guided.yaml
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --config configs/affordance_cpu/decoder_only.yaml --config configs/affordance_cpu/image_guided.yaml
model:
  init_args:
    decoder_upsample: image_guided
