"""benchmarks/pusht_table.py without the training: its evaluations are cached and reused,
its variants sample as the table says, and its reports are built from the results."""

from __future__ import annotations

import json
from pathlib import Path

import lightning
import pytest
import torch

from affordflow.policies import Policy


@pytest.fixture(scope="module")
def table(load_benchmark):
    return load_benchmark("pusht_table")


def _ckpt(path: Path, sampler: str, **kwargs) -> Path:
    torch.manual_seed(0)
    policy = Policy(shapes={"keypoint": [18], "agent_pos": [2]}, action_dim=2, sampler=sampler,
                    sampler_kwargs=kwargs, network_kwargs={"down_dims": [8, 16], "n_groups": 4, "time_embed_dim": 8},
                    use_ema=False)
    policy.normalizer.fit({"keypoint": torch.rand(64, 18) * 512, "agent_pos": torch.rand(64, 2) * 512,
                           "action": torch.rand(64, 2) * 512})
    torch.save({"state_dict": policy.state_dict(), "hyper_parameters": dict(policy.hparams),
                "pytorch-lightning_version": lightning.__version__}, path)
    return path


def test_evaluations_are_cached_and_sample_as_asked(table, tmp_path, monkeypatch):
    args = table.build_parser().parse_args(["--out", str(tmp_path), "--max_episode_steps", "16", "--threads", "1",
                                            "--timing_repeats", "2"])
    ddpm = _ckpt(tmp_path / "ddpm.ckpt", "ddpm", num_inference_steps=4)
    model, override = table.ROWS["DDIM"]
    first = table.evaluate(model, ddpm, override, 2, "a", 2, 2, args)
    assert first["n_replications"] == 2 and first["spec"]["range"] == "a"
    assert any("ddim sampler" in note for note in first["notes"])
    policy, _ = table._load(ddpm, override, 2, args)
    assert type(policy.sampler).__name__ == "DDIM" and policy.sampler.num_inference_steps == 2
    score = _ckpt(tmp_path / "score.ckpt", "score")
    policy, notes = table._load(score, table.ROWS["score"][1], 16, args)
    assert not policy.sampler.adaptive and policy.sampler.solver == "euler" and notes

    import affordflow.evaluate

    def not_again(*a, **k):
        raise AssertionError("a cached evaluation ran again")

    monkeypatch.setattr(affordflow.evaluate, "run_replications", not_again)
    assert table.evaluate(model, ddpm, override, 2, "a", 2, 2, args) == json.loads(json.dumps(first))
    with pytest.raises(AssertionError, match="ran again"):  # another size is another evaluation
        table.evaluate(model, ddpm, override, 2, "b", 2, 2, args)
    ms = table.time_chunk(model, ddpm, override, 2, args)
    assert ms > 0 and table.time_chunk(model, ddpm, override, 2, args) == ms


def test_reports(table, tmp_path):
    args = table.build_parser().parse_args(["--out", str(tmp_path), "--episodes", "5", "--replications", "2"])
    args.steps_episodes = 5
    cell = {"max_max_score": 0.9, "mean_max_score": 0.8, "std_max_score": 0.05}
    cells = {row: {r: cell for r in table.RANGES} for row in table.ROWS}
    text = table.table_markdown(cells, {row: 12.5 for row in table.ROWS}, args)
    assert "| DDIM | 0.900 / 0.800 (0.050) | 0.900 / 0.800 (0.050) | 12.5 |" in text
    assert "5 initial conditions x 2 replications" in text
    study = {series: {s: {"score": s / 16, "ms": float(s)} for s in table.STEP_COUNTS} for series in table.SERIES}
    text = table.steps_markdown(study, args)
    assert "| DDIM leading score | 0.062 | 0.125 | 0.250 | 0.500 | 1.000 |" in text
    table.steps_plot(study, tmp_path / "steps.png", args)
    assert (tmp_path / "steps.png").stat().st_size > 1000
