"""Does a trained policy use its observation? A probe for collapsed observation encoders.

    python benchmarks/observation_use.py --ckpt run/version_0/checkpoints/last.ckpt [--ckpt ...]
        [--batches 1] [--steps N]

For each checkpoint, on the first `--batches` batches of its own validation split (the
datamodule of the config.yaml saved beside the checkpoint, as benchmarks/adl_pipeline.py
reads it):
    feature spread    the observation encoder's output features, their standard deviation
                      over the items of a batch, averaged over features (what the training
                      callback ObservationUseMonitor logs); for the trained weights (EMA
                      where kept) and for a fresh initialisation of the same policy (seed 0).
                      A spread far below the initial one means the encoder learned to give
                      every item the same features: the policy cannot tell one observation
                      from another.
    error, own obs    the sampled chunk's mean per-step error to the demonstration (ADL: px
                      in 2D, cm in 3D; otherwise raw action units)
    error, other obs  the same noise, with each item given the next item's observation: no
                      larger than "own" when the policy ignores what it sees.
"""

from __future__ import annotations

import argparse
from itertools import islice
from pathlib import Path

import torch

from affordflow.callbacks.observation_use import feature_spread
from affordflow.metrics.trajectory import trajectory_error

from adl_scoring import validation_data  # benchmarks/ is on sys.path when this file runs


def chunk_error(prediction: torch.Tensor, target: torch.Tensor, space: str | None) -> float:
    """Mean per-step Euclidean error: affordflow's ADL metric (3D metres reported in cm), or
    raw action units for a datamodule without a trajectory space."""
    if space is not None:
        return float(trajectory_error(prediction, target, space))
    return float((prediction - target).norm(dim=-1).mean())


def shift_items(obs: dict) -> dict:
    """Each item gets the next item's observation (the last one the first's)."""
    return {key: value.roll(1, 0) for key, value in obs.items()}


def probe(ckpt: Path, batches: int, steps: int | None) -> dict:
    from affordflow.policies import Policy

    policy = Policy.load_from_checkpoint(ckpt, map_location="cpu").eval()
    datamodule = validation_data(ckpt, None)
    torch.manual_seed(0)
    fresh = Policy(**policy.hparams)  # the same policy, freshly initialised
    fresh.normalizer.load_state_dict(policy.normalizer.state_dict())
    space = getattr(datamodule, "trajectory_space", None)
    spread, spread_init, own, other = [], [], [], []
    for batch in islice(datamodule.val_dataloader(), batches):
        obs, target = batch["obs"], batch["action"]
        if len(target) < 2:
            continue  # one item cannot be given another item's observation
        spread.append(feature_spread(policy, policy._eval_model(), obs))
        spread_init.append(feature_spread(fresh, fresh.model, obs))
        for given, errors in ((obs, own), (shift_items(obs), other)):
            chunk = policy.predict_chunk(given, num_steps=steps, generator=torch.Generator().manual_seed(0))
            errors.append(chunk_error(chunk, target, space))
    if not own:
        raise SystemExit(f"{ckpt}: its validation split has no batch of two or more items to probe")
    mean = lambda values: sum(values) / len(values)  # noqa: E731
    return {"checkpoint": str(ckpt), "sampler": policy.hparams.sampler, "spread": mean(spread),
            "spread_init": mean(spread_init), "own": mean(own), "other": mean(other),
            "unit": {"3d": "cm", "2d": "px"}.get(space, "action units")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ckpt", type=Path, action="append", required=True, help="a policy's last.ckpt (repeatable)")
    parser.add_argument("--batches", type=int, default=1, help="validation batches per checkpoint (default 1)")
    parser.add_argument("--steps", type=int, default=None, help="sampling steps (default: the sampler's own)")
    args = parser.parse_args()
    if args.batches < 1:
        parser.error(f"--batches must be at least 1, got {args.batches}")
    missing = [str(ckpt) for ckpt in args.ckpt if not ckpt.is_file()]
    if missing:
        parser.error(f"no such checkpoint: {', '.join(missing)}")
    rows = [probe(ckpt.resolve(), args.batches, args.steps) for ckpt in args.ckpt]
    print("| checkpoint | sampler | feature spread | at init | error, own obs | error, other obs |")
    print("|---|---|---:|---:|---:|---:|")
    for row in rows:
        print(f"| {row['checkpoint']} | {row['sampler']} | {row['spread']:.4f} | {row['spread_init']:.4f} | "
              f"{row['own']:.2f} {row['unit']} | {row['other']:.2f} {row['unit']} |")


if __name__ == "__main__":
    main()
