"""The command lines `wandb agent` runs for a grid sweep file, built without a server.

`wandb agent` needs a wandb server to hand out runs; these helpers expand a grid sweep's
runs and make each run's command with wandb's own functions (`create_sweep_command`, which
fills `${envvar:NAME}`, and `create_sweep_command_args`, which makes `--key=value` from the
run's parameters), expanding the macro list (`${env}`, `${interpreter}`, `${program}`,
`${args}`, ...) as the agent's `_command_run` does (non-Windows). `tests/test_sweeps.py`
runs every command of every sweep file; `benchmarks/sweep_grid.py` runs a grid for real.
"""

from __future__ import annotations

import itertools


def grid(sweep: dict) -> list[dict]:
    """The grid's runs: every combination of the parameters' `values` (and fixed `value`s)."""
    names, choices = [], []
    for name, spec in sweep["parameters"].items():
        names.append(name)
        choices.append(spec["values"] if "values" in spec else [spec["value"]])
    return [dict(zip(names, combination)) for combination in itertools.product(*choices)]


def agent_command(sweep: dict, run: dict) -> list[str]:
    """The command `wandb agent` runs for `run` (wandb_agent.Agent._command_run, non-Windows)."""
    from wandb.sdk.launch.sweeps.utils import create_sweep_command, create_sweep_command_args

    command = create_sweep_command(list(sweep.get("command") or []))
    sweep_vars = create_sweep_command_args({"args": {k: {"value": v} for k, v in run.items()}})
    sweep_vars.update(interpreter=["python"], program=[sweep["program"]], env=["/usr/bin/env"],
                      args_json_file=["wandb/sweep-test/config-test.json"])
    out: list[str] = []
    for chunk in command:
        chunk = str(chunk)
        if chunk.startswith("${") and chunk.endswith("}"):
            out += sweep_vars.get(chunk[2:-1]) or []
        else:
            out.append(chunk)
    return out
