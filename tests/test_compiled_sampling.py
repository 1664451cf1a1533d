"""benchmarks/compiled_sampling.py runs its side-by-side table (here: the CPU, a small
U-Net, one round) and the compiled chunk agrees with eager."""

import re
import sys

import pytest


def test_table_has_every_variant_and_the_compiled_chunk_matches(load_benchmark, monkeypatch, capsys):
    bench = load_benchmark("compiled_sampling")
    monkeypatch.setattr(sys, "argv", ["compiled_sampling.py", "--device", "cpu", "--size", "small",
                                      "--cases", "flow 2", "--rounds", "1", "--calls", "2"])
    bench.main()
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if line.startswith("| chunk"))
    assert "eager ms" in header and "compiled ms" in header and "CUDA graphs" not in header  # no GPU variant on a CPU
    row = next(line for line in out.splitlines() if line.startswith("| flow 2 |"))
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    eager_ms, compiled_ms, speedup, diff = float(cells[1]), float(cells[2]), cells[3], float(cells[4])
    assert eager_ms > 0 and compiled_ms > 0 and re.fullmatch(r"\d+\.\d\dx", speedup)
    assert diff < 1e-4  # fp32 compiled against fp32 eager, same noise


def test_bad_cases_name_the_expected_form(load_benchmark):
    bench = load_benchmark("compiled_sampling")
    assert bench.parse_cases("flow 1, ddim 16") == [("flow", 1), ("ddim", 16)]
    with pytest.raises(SystemExit, match="'<flow|ddim> <steps>'"):
        bench.parse_cases("dopri 3")
