# ADL benchmark, the unified pipeline's check: the main job's flow policy trained on
# ground-truth heatmaps and validated on the heatmaps a trained affordance model predicts
# (val/trajectory_error is then the error of the whole instruction -> heatmap -> trajectory
# chain). It reads the affordance model's own data (same dataset, seed and val_fraction, so
# its validation scenes are the ones the affordance model never saw); the heatmap source
# resizes the 128 px predictions to the policy's 96 px. Train the affordance model first
# (docs/affordance.md):
#   python -m affordflow.sim.adl generate --scenes 1200 --out data/adl_1200_128 --seed 0 --image-size 128
#   python -m affordflow.fit --config configs/affordance_cpu/mae_pretrain.yaml
#   python -m affordflow.fit --config configs/affordance_cpu/pt_deep.yaml --model.init_args.vit_checkpoint=outputs/affordance_cpu_mae_pretrain/version_0/checkpoints/last.ckpt
# then
#   python -m affordflow.fit --config configs/adl_flow.yaml --config configs/adl/flow_val_predicted.yaml
data:
  init_args:
    data_dir: data/adl_1200_128
    num_scenes: 1200
    seed: 0
    val_fraction: 0.2
    heatmaps: sum
    heatmap_source: gt
    val_heatmap_source: outputs/affordance_cpu_pt_deep/version_0/checkpoints/last.ckpt
