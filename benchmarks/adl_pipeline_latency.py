"""Latency of the whole pipeline, per stage (issue: the paper's ~30 Hz on an RTX 4090 = 18.3 ms
affordance + 13.2 ms policy): instruction -> primitive (MiniLM), real-size PT-deep
affordance model (ViT-B/16 + CLIP ViT-B-16 text layers, random weights: the time does not
depend on them) at 224 px, and the main job's flow policy (ResNet-18 + ConditionalUnet1D)
at 224 px with 1 Euler step; batch 1, on this machine's CPU, fp32 and bf16.

    python benchmarks/adl_pipeline_latency.py [--rounds 7] [--threads 2]

bf16 here means bf16 weights and activations consumed directly by the kernels (the
model cast with `.to(torch.bfloat16)`, what `affordflow.predict --precision bf16` does),
not autocast, which re-casts fp32 weights on every call. Prints the median and min over
rounds of each stage and the end-to-end rate (affordance + policy, and with the instruction).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from affordflow.datamodules.adl import map_instruction
from affordflow.peft import AffordanceModule
from affordflow.policies import Policy

SIZE = 224


def affordance_model() -> AffordanceModule:
    return AffordanceModule(method="pt_deep", model_size="base", pretrained=False, image_size=SIZE).eval()


def policy_model() -> Policy:
    """The main job's policy (configs/adl_flow.yaml) at 224 px, with a fitted identity normalizer."""
    policy = Policy(shapes={"image": [4, SIZE, SIZE]}, action_dim=2, n_obs_steps=1, horizon=32, n_action_steps=32,
                    obs_encoder="image", obs_encoder_kwargs={"crop_shape": None, "feature_dim": 64, "num_keypoints": 32},
                    network="unet1d", network_kwargs={"down_dims": [64, 128, 256], "kernel_size": 5, "n_groups": 8},
                    sampler="flow", sampler_kwargs={"num_inference_steps": 1}).eval()
    policy.normalizer.fit({"action": torch.rand(100, 2) * SIZE})
    return policy


def timed(fn, rounds: int) -> list[float]:
    fn()  # warm-up (allocations, oneDNN primitive creation)
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        fn()
        times.append(1000 * (time.perf_counter() - start))
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    affordance, policy = affordance_model(), policy_model()
    image = torch.rand(1, 3, SIZE, SIZE)
    instruction, primitive = "I am hungry", "feed the human"
    map_instruction(instruction)  # load the encoder outside the timing

    rows = {}
    with torch.no_grad():
        rows["instruction -> primitive"] = {"fp32": timed(lambda: map_instruction(instruction), args.rounds)}
        heatmap = affordance.predict_heatmap(image, [primitive])
        obs = {"image": torch.cat([image, heatmap[:, None]], dim=1)[:, None]}
        rows["affordance (PT-deep ViT-B/16)"] = {"fp32": timed(lambda: affordance.predict_heatmap(image, [primitive]),
                                                               args.rounds)}
        policy.inference_precision = "fp32"
        rows["policy (flow, 1 step)"] = {"fp32": timed(lambda: policy.predict_chunk(obs), args.rounds)}
        policy.inference_precision = "bf16"  # the policy's default ("auto") on CPUs with AMX or AVX-512 bf16
        rows["policy (flow, 1 step)"]["bf16"] = timed(lambda: policy.predict_chunk(obs), args.rounds)
        # numerics are compared on the pre-decoder tokens: with random weights the decoder's
        # heatmap is nearly constant, so a heatmap difference would say nothing
        reference = affordance.features(image, [primitive]).tokens.float()
        affordance.to(torch.bfloat16)
        image_bf16 = image.to(torch.bfloat16)
        low = affordance.features(image_bf16, [primitive]).tokens.float()
        rows["affordance (PT-deep ViT-B/16)"]["bf16"] = timed(lambda: affordance(image_bf16, [primitive]), args.rounds)
        token_error = ((low - reference).norm() / reference.norm()).item()

    print(f"batch 1, {args.threads} threads, {args.rounds} rounds (median / min ms)")
    print("| stage | fp32 median | fp32 min | bf16 median | bf16 min |")
    print("|---|---|---|---|---|")
    medians = {}
    for stage, by_precision in rows.items():
        cells = []
        for precision in ("fp32", "bf16"):
            values = by_precision.get(precision)
            if values is None:
                values = by_precision["fp32"]  # stage not run in bf16: its fp32 time counts
                cells += ["(fp32)", ""]
            else:
                cells += [f"{statistics.median(values):.1f}", f"{min(values):.1f}"]
            medians[stage, precision] = statistics.median(values)
        print(f"| {stage} | " + " | ".join(cells) + " |")
    for precision in ("fp32", "bf16"):
        models = medians["affordance (PT-deep ViT-B/16)", precision] + medians["policy (flow, 1 step)", precision]
        total = models + medians["instruction -> primitive", precision]
        print(f"{precision}: affordance + policy {models:.1f} ms = {1000 / models:.1f} Hz; "
              f"with the instruction {total:.1f} ms = {1000 / total:.1f} Hz")
    print(f"bf16 vs fp32 affordance features (pre-decoder tokens): relative L2 difference {token_error:.2e}")


if __name__ == "__main__":
    main()
