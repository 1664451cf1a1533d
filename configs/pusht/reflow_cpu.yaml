# Reflow of a trained Push-T flow policy (affordflow/policies/reflow.py): the student starts
# from the teacher's weights and learns the straight path from each noise to the chunk the
# teacher makes of it (4 Euler steps), so that 1 step is enough; sampled with 1 step.
# Delta on the CPU flow run (train the teacher first, README "Push-T"):
#   python -m affordflow.fit --config configs/pusht/lowdim.yaml --config configs/pusht/lowdim_cpu.yaml --config configs/pusht/reflow_cpu.yaml --model.init_args.teacher_checkpoint=outputs/pusht_lowdim_cpu/version_0/checkpoints/last.ckpt
model:
  class_path: affordflow.policies.reflow.ReflowPolicy
  init_args:
    teacher_steps: 4
    sampler_kwargs: {num_inference_steps: 1, solver: euler}
    lr: 1.0e-4
    warmup_steps: 50
trainer:
  max_steps: 1000
