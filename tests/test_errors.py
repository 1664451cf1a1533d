"""Bad input gets one clear message: at the CLI one line and exit code 2, no traceback
(AFFORDFLOW_DEBUG=1 shows it); nothing already written is lost, and a failed or smoke run
leaves nothing behind. Covered one by one: misspelled keys and abbreviations, unknown
plug-in names and options, missing / corrupt / NaN datasets, checkpoints that are not
checkpoints, are truncated, are of another kind, or were trained on other shapes."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import zarr

from affordflow.errors import run_cli, user_error_message
from affordflow.fit import build_cli, entry, main
from affordflow.registry import NETWORKS, SAMPLERS, Registry

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"
BASE, CPU = str(CONFIGS / "pusht" / "lowdim.yaml"), str(CONFIGS / "pusht" / "lowdim_cpu.yaml")
CONFIG = ["--config", BASE, "--config", CPU]
QUIET = ["--progress_bar.refresh_rate=0", "--trainer.logger=lightning.pytorch.loggers.CSVLogger",
         "--trainer.logger.save_dir=outputs", "--trainer.callbacks=[]", "--data.init_args.max_episodes=3",
         "--model.init_args.network_kwargs={down_dims: [16, 32], n_groups: 4, time_embed_dim: 16}"]


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch, pusht_zarr):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("AFFORDFLOW_PUSHT_ZARR", str(pusht_zarr))
    monkeypatch.delenv("AFFORDFLOW_DEBUG", raising=False)


def one_line_error(args, capsys) -> str:
    """Run the fit CLI; it must fail with exit code 2 and exactly one line on stderr."""
    capsys.readouterr()
    assert entry([*CONFIG, *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("affordflow.fit: error: ") and "\n" not in err, err
    return err


def test_misspelled_key_on_command_line(capsys):
    assert "lrr" in one_line_error(["--model.init_args.lrr=0.1"], capsys)


def test_misspelled_key_in_yaml(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(Path(CPU).read_text().replace("warmup_steps:", "warmup_step:"))
    capsys.readouterr()
    assert entry(["--config", BASE, "--config", str(bad)]) == 2
    assert "warmup_step" in capsys.readouterr().err


def test_abbreviated_option_is_an_error(capsys):
    assert "max_step" in one_line_error(["--trainer.max_step=5"], capsys)


def test_unknown_sampler_lists_valid_names(capsys):
    with pytest.raises(KeyError, match="valid sampler names are: " + ", ".join(SAMPLERS.names())):
        build_cli([*CONFIG, "--model.init_args.sampler=flw"])
    assert "valid sampler names are" in one_line_error(["--model.init_args.sampler=flw"], capsys)


def test_unknown_sampler_option_lists_accepted_ones(capsys):
    with pytest.raises(TypeError, match=r"unknown option\(s\) \['num_step'\]; accepted options are: num_inference_steps"):
        build_cli([*CONFIG, "--model.init_args.sampler_kwargs={num_step: 4}"])
    assert "num_step" in one_line_error(["--model.init_args.sampler_kwargs={num_step: 4}"], capsys)


def test_unknown_conv_kernel_setting_fails_before_anything_is_written(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("AFFORDFLOW_CONV1D", "fast")
    assert "use one of measure, direct, matmul" in one_line_error(QUIET, capsys)
    assert not (tmp_path / "outputs").exists()


def test_missing_dataset_says_where_to_get_it(tmp_path, capsys):
    # the policy is built from the data's shapes, so a missing dataset stops the CLI at once
    with pytest.raises(Exception, match="pusht.zip"):
        build_cli([*CONFIG, f"--data.init_args.zarr_path={tmp_path / 'nowhere.zarr'}"])
    assert "pusht.zip" in one_line_error([f"--data.init_args.zarr_path={tmp_path / 'nowhere.zarr'}"], capsys)


def test_corrupt_dataset_is_reported(tmp_path):
    broken = tmp_path / "broken.zarr"
    broken.mkdir()
    (broken / ".zgroup").write_text('{"zarr_format": 2}')
    with pytest.raises(ValueError, match="not a readable Push-T zarr"):
        build_cli([*CONFIG, f"--data.init_args.zarr_path={broken}"])


def copy_slice(pusht_zarr: Path, out: Path) -> Path:
    import shutil

    shutil.copytree(pusht_zarr, out)
    return out


def test_corrupt_chunk_names_the_array_and_its_file(tmp_path, pusht_zarr, capsys):
    damaged = copy_slice(pusht_zarr, tmp_path / "damaged.zarr")
    chunk = damaged / "data" / "action" / "2.0"
    data = bytearray(chunk.read_bytes())
    data[20:40] = b"x" * 20
    chunk.write_bytes(bytes(data))
    err = one_line_error([f"--data.init_args.zarr_path={damaged}", "--trainer.max_steps=1", *QUIET], capsys)
    assert "data/action" in err and str(chunk) in err
    assert not (tmp_path / "outputs").exists() or not any((tmp_path / "outputs").rglob("version_*"))


def test_nan_in_the_data_is_named(tmp_path, pusht_zarr, capsys):
    damaged = copy_slice(pusht_zarr, tmp_path / "nan.zarr")
    root = zarr.open(str(damaged), mode="r+")
    state = np.asarray(root["data/state"][:])
    state[5, 0] = np.nan
    root["data/state"][:] = state
    err = one_line_error([f"--data.init_args.zarr_path={damaged}", "--trainer.max_steps=1", *QUIET], capsys)
    assert "NaN or inf" in err and "agent_pos" in err and "[5]" in err


@pytest.fixture
def trained_ckpt(tmp_path) -> Path:
    cli = main([*CONFIG, *QUIET, "--trainer.max_steps=2", "--trainer.limit_val_batches=0"])
    return Path(cli.trainer.log_dir) / "checkpoints" / "last.ckpt"


def test_not_a_checkpoint_and_a_truncated_one(tmp_path, trained_ckpt, capsys):
    text = tmp_path / "notes.ckpt"
    text.write_text("hello")
    assert "not a readable checkpoint" in one_line_error([f"--ckpt_path={text}", *QUIET], capsys)
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(trained_ckpt.read_bytes()[:4096])
    assert "truncated" in one_line_error([f"--ckpt_path={truncated}", *QUIET], capsys)
    assert "does not exist" in one_line_error([f"--ckpt_path={tmp_path / 'nowhere.ckpt'}", *QUIET], capsys)


def test_checkpoint_trained_on_other_shapes(trained_ckpt, capsys):
    err = one_line_error([f"--ckpt_path={trained_ckpt}", "--data.init_args.obs_type=image", *QUIET,
                          "--model.init_args.obs_encoder=image"], capsys)
    assert "other data" in err and "shapes" in err


def test_affordance_checkpoint_where_a_policy_is_expected(tmp_path, adl_cache, capsys):
    affordance = main(["--config", str(CONFIGS / "adl_affordance_pt_deep_tiny.yaml"), "--trainer.max_steps=1",
                       "--trainer.limit_val_batches=0", "--trainer.callbacks=[]", "--progress_bar.refresh_rate=0",
                       "--trainer.logger=lightning.pytorch.loggers.CSVLogger", "--trainer.logger.save_dir=outputs",
                       "--data.init_args.num_scenes=3", "--data.init_args.image_size=32", "--data.init_args.batch_size=2"])
    ckpt = Path(affordance.trainer.log_dir) / "checkpoints" / "last.ckpt"
    err = one_line_error([f"--ckpt_path={ckpt}", *QUIET], capsys)
    assert "affordance-model checkpoint" in err and "policy checkpoint" in err


def test_debug_shows_the_traceback(monkeypatch):
    monkeypatch.setenv("AFFORDFLOW_DEBUG", "1")
    with pytest.raises(KeyError, match="valid sampler names"):
        entry([*CONFIG, "--model.init_args.sampler=flw"])


def test_a_bug_keeps_its_traceback():
    def buggy(argv):
        return [][1]  # IndexError: not bad input, a bug

    with pytest.raises(IndexError):
        run_cli(buggy, [])
    assert user_error_message(ValueError("raised outside affordflow")) is None


def test_python_m_prints_one_line(tmp_path, pusht_zarr):
    result = subprocess.run([sys.executable, "-m", "affordflow.fit", *CONFIG, "--model.init_args.sampler=flw"],
                            capture_output=True, text=True, cwd=tmp_path,
                            env={**__import__("os").environ, "PYTHONPATH": str(REPO), "WANDB_MODE": "disabled"})
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if "error" in line.lower()]
    assert lines == ["affordflow.fit: error: unknown sampler 'flw'; valid sampler names are: "
                     + ", ".join(SAMPLERS.names())], result.stderr[-2000:]


def test_fast_dev_run_writes_no_checkpoint(tmp_path):
    main([*CONFIG, *QUIET, "--trainer.fast_dev_run=1"])
    assert not list(tmp_path.rglob("*.ckpt"))


def test_failed_run_leaves_no_version_folder_and_keeps_older_runs(tmp_path, trained_ckpt, capsys):
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    one_line_error([f"--data.init_args.zarr_path={tmp_path / 'nowhere.zarr'}", *QUIET], capsys)
    one_line_error(["--model.init_args.sampler=flw", *QUIET], capsys)
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_registry_refuses_duplicates_and_names_choices():
    registry = Registry("widget")

    @registry.register("a")
    class A:
        pass

    with pytest.raises(ValueError, match="already registered"):
        registry.register("a")(type("B", (), {}))
    with pytest.raises(KeyError, match="valid widget names are: a"):
        registry.get("b")
    assert registry.names() == ["a"]
    assert "flow" in SAMPLERS.names() and "unet1d" in NETWORKS.names()


def test_print_config_shows_the_resolved_config(capsys):
    with pytest.raises(SystemExit) as exit_info:
        build_cli([*CONFIG, "--model.init_args.lr=0.002", "--print_config"])
    assert exit_info.value.code in (0, None)
    out = capsys.readouterr().out
    assert "class_path: affordflow.policies.Policy" in out and "lr: 0.002" in out
