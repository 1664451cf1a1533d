"""Training throughput: the Push-T CPU fit end to end, and the compute step alone, each
against its baseline in the same run.

    python benchmarks/train_throughput.py [--rounds 3] [--steps 160] [--warmup 40]
    python benchmarks/train_throughput.py --only fit       # or: --only step, --only ema
    python benchmarks/train_throughput.py --only losses     # fixed-seed loss curves, before vs after

1. End to end: `python -m affordflow.fit --config configs/pusht/lowdim.yaml --config
   configs/pusht/lowdim_cpu.yaml` (4.6M-parameter U-Net, batch 128) through the real CLI,
   for `--steps` optimizer steps with the rollout callback, validation and the progress
   bar off and a CSV logger. "before" is the same fit with the data path and step of
   main before this change put back: a per-item DataLoader with default collation and
   torch's shuffling, a `torch.isfinite(loss)` host check every step, a per-tensor
   EMA update, and torch's direct convolution for layers under 512 input channels
   (benchmarks/conv_before.py; the optimizer is the same in both). "affordflow bf16-mixed" adds
   `--trainer.precision=bf16-mixed`. steps/s is timed from step `--warmup` on; "data
   wait" is the share of that time spent in the training loop's `next(dataloader)`
   (Lightning's profiler).
2. Compute step: one training step of the paper-size network (63.6M parameters) at
   batch 64: flow-matching loss, backward, gradient clipping at 1.0, AdamW. "plain" is
   the textbook PyTorch loop in fp32 on the bare network; the others run the Policy's
   loss and optimizer, "before" with main's previous convolution kernels (see STEP_VARIANTS).
3. EMA update of the paper-size network: affordflow's EMA against diffusers' EMAModel
   and Lightning's EMAWeightAveraging (torch's AveragedModel), ms per update.

Variants alternate within each round; tables show medians over rounds.
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch
from lightning.pytorch.callbacks import Callback
from torch.utils.data import DataLoader, Dataset

from conv_before import use_before_convs, use_plain_convs

from affordflow.fit import build_cli
from affordflow.nn.lowp import cpu_has_bf16_kernels
from affordflow.nn.unet1d import ConditionalUnet1D
from affordflow.policies import Policy

REPO = Path(__file__).resolve().parents[1]
CONFIGS = [REPO / "configs" / "pusht" / "lowdim.yaml", REPO / "configs" / "pusht" / "lowdim_cpu.yaml"]
FETCH = "[_TrainingEpochLoop].train_dataloader_next"


class StepClock(Callback):
    """Wall-clock time of every training step end."""

    def __init__(self):
        self.ends: list[float] = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        self.ends.append(time.perf_counter())


class PerItem(Dataset):
    """The windows one `__getitem__` at a time (hides the dataset's batched `__getitems__`)."""

    def __init__(self, windows):
        self.windows = windows

    def __len__(self):
        return len(self.windows)

    def __getitem__(self, index):
        return self.windows[index]


def restore_before(cli) -> None:
    """Put main's data path, per-step checks and convolution kernels back into a built CLI
    (the baseline)."""
    policy, datamodule = cli.model, cli.datamodule

    def train_dataloader():  # per-item __getitem__ + default_collate, torch's RandomSampler
        datamodule._ensure_loaded()
        return DataLoader(PerItem(datamodule.train_set), batch_size=datamodule.batch_size, shuffle=True, num_workers=0)

    def check_finite(loss):  # a host sync every step
        if not torch.isfinite(loss):
            raise FloatingPointError("non-finite loss")

    @torch.no_grad()
    def ema_update(model, step):  # one small lerp per tensor
        decay = policy.ema.decay(step)
        for averaged, current in zip(policy.ema.averaged.parameters(), model.parameters()):
            averaged.lerp_(current.detach(), 1.0 - decay)
        for averaged, current in zip(policy.ema.averaged.buffers(), model.buffers()):
            averaged.copy_(current)

    datamodule.train_dataloader = train_dataloader
    policy._check_finite = check_finite
    policy.ema.update = ema_update
    use_before_convs(policy)  # torch's direct convolution below 512 input channels


def fit_once(variant: str, steps: int, warmup: int, root: str, extra=()) -> tuple[float, float, Path]:
    """(steps/s, data-wait fraction, log folder) of one fit of the CPU config."""
    args = [a for config in CONFIGS for a in ("--config", str(config))] + [
        f"--trainer.max_steps={steps}", "--trainer.callbacks=[]", "--trainer.limit_val_batches=0",
        "--trainer.num_sanity_val_steps=0", "--progress_bar.refresh_rate=0", "--trainer.enable_model_summary=false",
        "--trainer.logger=lightning.pytorch.loggers.CSVLogger", f"--trainer.logger.save_dir={root}",
        f"--trainer.logger.name={variant.replace(' ', '_')}", f"--trainer.default_root_dir={root}",
        "--trainer.profiler=lightning.pytorch.profilers.SimpleProfiler",
        f"--trainer.profiler.dirpath={root}", f"--trainer.profiler.filename={variant}_profile", *extra,
    ]
    if variant.endswith("bf16-mixed"):
        args.append("--trainer.precision=bf16-mixed")
    cli = build_cli(args)
    if variant == "before":
        restore_before(cli)
    clock = StepClock()
    cli.trainer.callbacks.append(clock)
    cli.trainer.fit(cli.model, datamodule=cli.datamodule)
    ends = clock.ends
    elapsed = ends[-1] - ends[warmup - 1]
    fetches = cli.trainer.profiler.recorded_durations[FETCH]
    # fetch i precedes step i (the first is the prefetch when the epoch starts)
    waited = sum(fetches[warmup + 1 : len(ends) + 1])
    return (len(ends) - warmup) / elapsed, waited / elapsed, Path(cli.trainer.log_dir)


def logged_losses(log_dir: Path) -> list[float]:
    with open(log_dir / "metrics.csv") as f:
        rows = [row for row in csv.DictReader(f) if row.get("train/loss")]
    return [float(row["train/loss"]) for row in sorted(rows, key=lambda row: int(row["step"]))]


def compare_losses(steps: int, window: int, root: str) -> None:
    """Fixed-seed loss curves: before vs affordflow (seed 42), and before with seed 43 as
    the seed-to-seed spread the difference is judged against."""
    runs = {}
    for name, variant, seed in [("before", "before", 42), ("affordflow", "affordflow", 42),
                                ("affordflow bf16", "affordflow bf16-mixed", 42), ("before, seed 43", "before", 43)]:
        extra = ["--trainer.log_every_n_steps=1", f"--seed_everything={seed}"]
        runs[name] = logged_losses(fit_once(variant, steps, 1, root, extra)[2])
    print(f"\nmean train/loss per {window} steps (fixed seed, CPU config, {steps} steps)")
    print(f"{'steps':>11} | " + " | ".join(f"{name:>15}" for name in runs))
    for start in range(0, steps, window):
        means = [statistics.fmean(losses[start : start + window]) for losses in runs.values()]
        print(f"{start:>5}-{start + window - 1:<5} | " + " | ".join(f"{m:15.4f}" for m in means))
    before, after, bf16, reseeded = (runs[n] for n in runs)
    same = sum(a == b for a, b in zip(before, after))
    print(f"bit-identical steps, before vs affordflow: {same} of {len(before)}")
    for name, other in [("affordflow", after), ("affordflow bf16", bf16), ("before, seed 43", reseeded)]:
        tail = [abs(a - b) for a, b in zip(before[window:], other[window:])]
        print(f"mean |loss - before| after step {window}: {name}: {statistics.fmean(tail):.4f}")


# ---------------------------------------------------------------- compute step
def paper_network() -> ConditionalUnet1D:
    torch.manual_seed(0)
    return ConditionalUnet1D(input_dim=2, global_cond_dim=40, horizon=16, down_dims=[256, 512, 1024])


def make_step(variant: str, batch: int):
    """One training step: "plain" on the bare network, the others through the Policy."""
    generator = torch.Generator().manual_seed(0)
    obs = {"keypoint": torch.randn(batch, 2, 18, generator=generator),
           "agent_pos": torch.randn(batch, 2, 2, generator=generator)}
    action = torch.randn(batch, 16, 2, generator=generator)
    hyper = dict(lr=1e-4, weight_decay=1e-6, betas=(0.95, 0.999))
    if variant == "plain":
        net = use_plain_convs(paper_network())  # plain PyTorch layers: torch's direct convolution
        optimizer = torch.optim.AdamW(net.parameters(), **hyper)
        cond = torch.cat([obs["agent_pos"], obs["keypoint"]], dim=-1).flatten(1)

        def loss_fn():  # flow matching written out: x_t = t x1 + (1 - t) x0, target x1 - x0
            x0, t = torch.randn_like(action), torch.rand(batch)
            x_t = t[:, None, None] * action + (1 - t[:, None, None]) * x0
            return torch.nn.functional.mse_loss(net(x_t, t, cond), action - x0)
        params = list(net.parameters())
    else:
        torch.manual_seed(0)
        policy = Policy(shapes={"keypoint": [18], "agent_pos": [2]}, action_dim=2,
                        network_kwargs={"down_dims": [256, 512, 1024]}, use_ema=False)
        policy.normalizer.fit({"keypoint": torch.randn(100, 18), "agent_pos": torch.randn(100, 2),
                               "action": torch.randn(100, 2)})
        if variant == "before":
            use_before_convs(policy)
        params = list(policy.model.parameters())
        autocast = variant == "affordflow bf16-mixed"
        optimizer = torch.optim.AdamW(params, **hyper, fused=True)  # as Policy.configure_optimizers

        def loss_fn():  # what Lightning runs for training_step under --trainer.precision
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
                return policy.compute_loss({"obs": obs, "action": action}, policy.model)

    return training_step(loss_fn, optimizer, params)


def training_step(loss_fn, optimizer, params):
    """One optimizer step as the fit runs it: loss, backward, gradient clipping at 1.0, step."""
    def step():
        loss = loss_fn()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        optimizer.step()

    return step


STEP_VARIANTS = {
    "plain": "the bare network with nn.Conv1d layers, fp32, torch's default (foreach) AdamW",
    "before": "Policy.compute_loss with main's previous convs (F.unfold matmul from 512 channels), fp32, fused AdamW",
    "affordflow": "Policy.compute_loss (each conv: the kernel measured faster), fp32, AdamW(fused=True)",
    "affordflow bf16-mixed": "the same under --trainer.precision=bf16-mixed (bf16 autocast; AMX or AVX-512 bf16)",
}


def bench_steps(rounds: int, batch: int, repeats: int, with_bf16: bool) -> dict[str, float]:
    steps = {name: make_step(name, batch) for name in STEP_VARIANTS if with_bf16 or "bf16" not in name}
    for step in steps.values():
        step()  # warm
    times = {name: [] for name in steps}
    for _ in range(rounds):
        for name, step in steps.items():
            per_call = []
            for _ in range(repeats):
                start = time.perf_counter()
                step()
                per_call.append(time.perf_counter() - start)
            times[name].append(statistics.median(per_call))
    return {name: batch / statistics.median(values) for name, values in times.items()}


# ---------------------------------------------------------------- EMA update
def bench_ema(rounds: int, repeats: int = 5) -> dict[str, float]:
    """ms per EMA update of the paper-size network: ours against diffusers and Lightning."""
    from diffusers.training_utils import EMAModel
    from torch.optim.swa_utils import AveragedModel, get_ema_avg_fn, get_ema_multi_avg_fn

    from affordflow.policies.ema import EMA

    net = paper_network()
    ours = EMA(net, power=0.75, max_decay=0.9999)

    @torch.no_grad()
    def per_tensor(step):  # main's update before this change
        for averaged, current in zip(ours.averaged.parameters(), net.parameters()):
            averaged.lerp_(current, 1.0 - ours.decay(step))

    diffusers_foreach = EMAModel(net.parameters(), decay=0.9999, power=0.75, use_ema_warmup=True, foreach=True)
    diffusers_loop = EMAModel(net.parameters(), decay=0.9999, power=0.75, use_ema_warmup=True, foreach=False)
    # Lightning's EMAWeightAveraging wraps AveragedModel(avg_fn=get_ema_avg_fn(decay)) over the whole module
    lightning_ema = AveragedModel(net, avg_fn=get_ema_avg_fn(0.999), use_buffers=True)
    multi_ema = AveragedModel(net, multi_avg_fn=get_ema_multi_avg_fn(0.999), use_buffers=True)
    updates = {
        "affordflow EMA (foreach lerp)": lambda n: ours.update(net, n),
        "before: per-tensor lerp": per_tensor,
        "diffusers EMAModel, foreach": lambda n: diffusers_foreach.step(net.parameters()),
        "diffusers EMAModel, loop": lambda n: diffusers_loop.step(net.parameters()),
        "Lightning EMAWeightAveraging (AveragedModel avg_fn)": lambda n: lightning_ema.update_parameters(net),
        "AveragedModel multi_avg_fn (foreach)": lambda n: multi_ema.update_parameters(net),
    }
    times = {name: [] for name in updates}
    for r in range(rounds):
        for name, update in updates.items():
            update(10)
            per_call = []
            for i in range(repeats):
                start = time.perf_counter()
                update(100 + i)
                per_call.append(time.perf_counter() - start)
            times[name].append(statistics.median(per_call))
    return {name: 1e3 * statistics.median(values) for name, values in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=160, help="optimizer steps per fit")
    parser.add_argument("--warmup", type=int, default=40, help="steps before the clock starts")
    parser.add_argument("--batch", type=int, default=64, help="batch of the compute-step benchmark")
    parser.add_argument("--only", choices=["fit", "step", "ema", "losses"],
                        help="one part; losses (not in the default run) compares fixed-seed loss curves")
    parser.add_argument("--loss-steps", type=int, default=600, help="steps per run of --only losses")
    args = parser.parse_args()
    os.environ.setdefault("WANDB_MODE", "disabled")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")

    # bf16 autocast without AMX or AVX-512 bf16 runs emulated bf16 kernels, many times slower: not worth timing
    with_bf16 = cpu_has_bf16_kernels()
    if not with_bf16:
        print("no bf16 kernels on this CPU (neither AMX nor AVX-512 bf16): the bf16-mixed variants are left out")
    if args.only in (None, "fit"):
        results = {"before": [], "affordflow": []} | ({"affordflow bf16-mixed": []} if with_bf16 else {})
        with tempfile.TemporaryDirectory() as root:
            for r in range(args.rounds):
                for variant in results:
                    results[variant].append(fit_once(variant, args.steps, args.warmup, root))
                    print(f"  round {r}: {variant}: {results[variant][-1][0]:.2f} steps/s", flush=True)
        print(f"\nend to end, Push-T CPU config (4.6M U-Net, batch 128), steps {args.warmup}-{args.steps}, "
              f"median of {args.rounds} rounds")
        print(f"{'':>21} | {'steps/s':>8} | {'data wait':>9} | rounds (steps/s)")
        base = statistics.median(r[0] for r in results["before"])
        for variant, runs in results.items():
            rate, wait = statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)
            print(f"{variant:>21} | {rate:8.2f} | {100 * wait:8.1f}% | {', '.join(f'{r[0]:.2f}' for r in runs)}"
                  + (f"   ({rate / base:.2f}x)" if variant != "before" else ""))

    if args.only == "losses":
        with tempfile.TemporaryDirectory() as root:
            compare_losses(args.loss_steps, min(100, max(1, args.loss_steps // 4)), root)

    if args.only in (None, "ema"):
        costs = bench_ema(args.rounds)
        print(f"\nEMA update, paper-size U-Net (63.6M parameters), ms per update, median of {args.rounds} rounds")
        for name, ms in costs.items():
            print(f"{name:>52} | {ms:7.1f} ms")

    if args.only in (None, "step"):
        rates = bench_steps(args.rounds, args.batch, repeats=3, with_bf16=with_bf16)
        print(f"\ncompute step, paper-size U-Net (63.6M), batch {args.batch}, median of {args.rounds} rounds")
        for name, rate in rates.items():
            print(f"{name:>21} | {rate:7.1f} samples/s | {rate / rates['plain']:.2f}x | {STEP_VARIANTS[name]}")


if __name__ == "__main__":
    main()
