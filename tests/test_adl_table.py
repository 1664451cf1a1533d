"""benchmarks/adl_table.py end to end at toy size: every Table 2 row is trained, sampled as
it says (DDIM = the DDPM model with the DDIM schedule) and reported."""

from __future__ import annotations

import json
import sys

from affordflow.sim.adl.generate import generate_dataset


def test_adl_table_trains_evaluates_and_reports_every_row(tmp_path, monkeypatch, load_benchmark):
    data = generate_dataset(tmp_path / "adl", num_scenes=6, image_size=96, progress=False)
    table = load_benchmark("adl_table")
    work = tmp_path / "work"
    monkeypatch.setattr(sys, "argv", ["adl_table.py", "--work_dir", str(work), "--spaces", "2d", "3d", "--max_steps", "2",
                                      "--data_dir", str(data), "--num_scenes", "6", "--timing_repeats", "1", "--eval_batches", "1"])
    table.main()
    result = json.loads((work / "adl_table.json").read_text())
    rows = {row["method"]: row for row in result["rows"]}
    assert list(rows) == [label for label, *_ in table.ROWS]
    assert all(row["error_2d_px"] > 0 and row["error_3d_cm"] > 0 and row["ms_per_chunk"] > 0 for row in rows.values())
    # DDIM and DDPM rows sample the same trained model differently (at one trailing step both
    # return the model's clean-sample prediction, so they differ from two steps on)
    assert rows["DDIM, 4 steps"]["model"] == rows["DDPM, 4 steps"]["model"] == "ddpm"
    assert rows["DDIM, 4 steps"]["error_2d_px"] != rows["DDPM, 4 steps"]["error_2d_px"]
    for space in ("2d", "3d"):  # flow, flow transformer, DDPM, BC: trained once each per space
        assert len(list(work.glob(f"*_{space}_*/done"))) == 4
    markdown = (work / "adl_table.md").read_text()
    assert "| transformer BC |" in markdown and "2D error (px at 224)" in markdown and "3D error (cm)" in markdown
