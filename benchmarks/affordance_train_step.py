"""One affordance training step, the text layers run per row ("before") against once per
distinct instruction (affordflow's `distinct_rows`), side by side in one run.

    python benchmarks/affordance_train_step.py                  # CPU config and real size
    python benchmarks/affordance_train_step.py --only cpu --rounds 5

A step is forward, MSE against a random target, backward and AdamW over the trainable
parameters, on a batch whose instructions are drawn like a training batch (uniformly from
the 10 ADL tasks, so a batch of 32 holds at most 10 distinct ones). "before" patches
`distinct_rows` to the identity, which is what every method did until this change.
- cpu: configs/affordance_cpu/pt_deep.yaml's model (ViT width 192 / 6 layers at 128 px,
  the packaged all-MiniLM-L6-v2 layers), batch 32;
- real: PT-deep at real size (ViT-B/16 + CLIP ViT-B-16 text, random weights, 224 px), batch 8.
Weights are random: the cost of a step does not depend on them. Medians over --rounds of
--steps timed steps each, after one warm-up step.
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import torch
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's affordflow

import affordflow.peft.prompt_tuning as prompt_tuning  # noqa: E402
import affordflow.peft.text as text  # noqa: E402
import affordflow.peft.xattn as xattn  # noqa: E402
from affordflow.peft import AffordanceModule  # noqa: E402
from affordflow.sim.adl.tasks import TASKS  # noqa: E402


def every_row(token_ids: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The old behaviour: each row is its own instruction."""
    return token_ids, torch.arange(len(token_ids), device=token_ids.device)


@contextmanager
def text_per_row():
    modules = (text, prompt_tuning, xattn)
    saved = [module.distinct_rows for module in modules]
    for module in modules:
        module.distinct_rows = every_row
    try:
        yield
    finally:
        for module, original in zip(modules, saved):
            module.distinct_rows = original


def cpu_model() -> tuple[AffordanceModule, int, int]:
    config = yaml.safe_load((REPO / "configs" / "affordance_cpu" / "pt_deep.yaml").read_text())
    kwargs = dict(config["model"]["init_args"])
    kwargs.update(image_size=config["data"]["init_args"]["image_size"])
    return AffordanceModule(**kwargs), kwargs["image_size"], config["data"]["init_args"]["batch_size"]


def real_model() -> tuple[AffordanceModule, int, int]:
    return AffordanceModule(method="pt_deep", pretrained=False), 224, 8


def step_seconds(model: AffordanceModule, size: int, batch: int, steps: int) -> float:
    instructions = list(TASKS)  # the datamodule's instruction is the task name
    rng = random.Random(0)
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)
    images = torch.rand(batch, 3, size, size)
    target = torch.rand(batch, size, size) * 1e-2

    def step() -> None:
        texts = [rng.choice(instructions) for _ in range(batch)]
        loss = torch.nn.functional.mse_loss(model(images, texts), target)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    step()  # warm-up
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", choices=["cpu", "real"], default=None)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    builders = {"cpu": cpu_model, "real": real_model}
    print(f"torch {torch.__version__}, {args.threads} threads, medians of {args.rounds} rounds x {args.steps} steps")
    print("| model | batch | before: text per row (samples/s) | affordflow: per instruction (samples/s) | speedup |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for name, build in builders.items():
        if args.only not in (None, name):
            continue
        torch.manual_seed(0)
        model, size, batch = build()
        model.train()
        before, after = [], []
        for _ in range(args.rounds):  # alternate, so drift on a noisy machine hits both
            with text_per_row():
                before.append(step_seconds(model, size, batch, args.steps))
            after.append(step_seconds(model, size, batch, args.steps))
        b, a = statistics.median(before), statistics.median(after)
        print(f"| {name} | {batch} | {batch / b:.1f} | {batch / a:.1f} | {b / a:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
