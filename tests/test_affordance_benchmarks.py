"""The affordance benchmarks' own logic: Table 1's checks per family of rows, and the U-Net bound
runs end to end on a tiny generated set."""

from __future__ import annotations

import json
import sys

import torch

from affordflow.sim.adl.generate import generate_dataset


def _row(centre: float) -> dict:
    return dict(mse=5e-3, centre_px=centre, learnable_params=1e6, steps=150, train_s=60.0)


def test_table_checks_the_target_and_orderings_within_each_tag(capsys, load_benchmark):
    table = load_benchmark("affordance_table")
    results = {
        "references": {"all_zero": dict(mse=6e-3, centre_px=28.0, maps=10), "per_task_mean": dict(mse=5e-3, centre_px=24.0, maps=10)},
        "rows": {"pt_deep": _row(20.0), "decoder_only": _row(21.0),
                 "pt_deep@guided": _row(7.0), "decoder_only@guided": _row(6.0), "pt_shallow@other": _row(1.0)},
    }
    table.print_table(results, image_size=128)
    out = capsys.readouterr().out
    assert "target PT-deep centre error <= 1/3 of per-task mean (8.00 px): 20.00 px -> NOT reached" in out
    assert "target PT-deep [guided] centre error <= 1/3 of per-task mean (8.00 px): 7.00 px -> reached" in out
    assert "ordering PT-deep (MAE backbone) < decoder-only (centre error): 20.00 vs 21.00 -> holds" in out
    assert "ordering [guided] PT-deep (MAE backbone) < decoder-only (centre error): 7.00 vs 6.00 -> does NOT hold" in out
    assert "[other]" in out and "target PT-deep [other]" not in out  # no pt_deep in that family: no check


def test_unet_bound_trains_and_reports_on_a_tiny_set(tmp_path, monkeypatch, load_benchmark):
    bound = load_benchmark("affordance_cnn_bound")
    net = bound.UNet()
    assert net(torch.rand(2, 3, 64, 64)).shape == (2, 10, 64, 64)
    data = generate_dataset(tmp_path / "adl", num_scenes=5, image_size=64, progress=False)
    out = tmp_path / "bound.json"
    monkeypatch.setattr(sys, "argv", ["affordance_cnn_bound.py", "--data-dir", str(data), "--num-scenes", "5",
                                      "--image-size", "64", "--eval-scenes", "1", "--steps", "2", "--eval-every", "2",
                                      "--batch-size", "2", "--out", str(out)])
    bound.main()
    results = json.loads(out.read_text())
    assert [point["step"] for point in results["curve"]] == [2]
    assert results["curve"][0]["maps"] == 10 and results["curve"][0]["centre_px"] > 0
    assert set(results["references"]) == {"all_zero", "per_task_mean"}
