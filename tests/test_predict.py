"""`python -m affordflow.predict`: instruction + image -> heatmap -> trajectory, its picture and
JSON line, the Python API, and one clear line (exit 2, nothing written) for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from affordflow.fit import main as fit
from affordflow.predict import Pipeline, entry

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"
SIZE, SCENES = 64, 5
COMMON = ["--progress_bar.refresh_rate=0", "--trainer.logger=lightning.pytorch.loggers.CSVLogger",
          "--trainer.max_steps=1", "--trainer.max_epochs=-1", "--trainer.limit_val_batches=0", "--trainer.callbacks=[]",
          f"--data.init_args.num_scenes={SCENES}", "--data.init_args.batch_size=2"]
TINY_POLICY = ["--model.init_args.network_kwargs={down_dims: [16, 32], n_groups: 4, time_embed_dim: 16}",
               f"--data.init_args.image_size={SIZE}"]


def train(args: list[str], out: Path) -> Path:
    cli = fit([*args, *COMMON, f"--trainer.logger.save_dir={out}"])
    return Path(cli.trainer.log_dir) / "checkpoints" / "last.ckpt"


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory, adl_cache):
    out = tmp_path_factory.mktemp("predict_runs")
    return {
        # the affordance model at half the policy's size: predict resizes between them
        "affordance": train(["--config", str(CONFIGS / "adl_affordance_pt_deep_tiny.yaml"),
                             f"--data.init_args.image_size={SIZE // 2}"], out),
        "policy": train(["--config", str(CONFIGS / "adl_flow.yaml"), *TINY_POLICY], out),
        "policy_3d": train(["--config", str(CONFIGS / "adl_flow.yaml"), "--config", str(CONFIGS / "adl/flow_rgbd_3d.yaml"),
                            *TINY_POLICY], out),
        "e2e": train(["--config", str(CONFIGS / "adl_flow.yaml"), "--config", str(CONFIGS / "adl/flow_e2e.yaml"),
                      *TINY_POLICY], out),
    }


@pytest.fixture(scope="module")
def scene(adl_cache) -> Path:
    from affordflow.sim.adl.generate import default_dataset

    return default_dataset(SCENES, 0, SIZE) / "scenes" / "scene_00001.npz"


def run(args, capsys):
    capsys.readouterr()
    code = entry([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out.strip(), captured.err.strip()


def test_scene_to_overlay_and_json_line(ckpts, scene, tmp_path, capsys):
    out = tmp_path / "overlay.png"
    code, stdout, _ = run(["--affordance", ckpts["affordance"], "--policy", ckpts["policy"], "--scene", scene,
                           "--instruction", "I am hungry", "--num_steps", 1, "--out", out], capsys)
    assert code == 0 and out.is_file()
    line = json.loads(stdout)
    assert line["primitive"] == "feed the human" and line["overlay"] == str(out)
    assert np.asarray(line["waypoints_px"]).shape == (32, 2)
    assert set(line["ms"]) == {"instruction", "affordance", "policy", "total"}


def test_3d_trajectories_are_projected_with_the_scene_camera(ckpts, scene, tmp_path, capsys):
    out = tmp_path / "overlay3d.png"
    code, stdout, _ = run(["--affordance", ckpts["affordance"], "--policy", ckpts["policy_3d"], "--scene", scene,
                           "--instruction", "brush my teeth", "--out", out], capsys)
    assert code == 0 and out.is_file()
    line = json.loads(stdout)
    metres, pixels = np.asarray(line["waypoints_m"]), np.asarray(line["waypoints_px"])
    assert metres.shape == (32, 3) and pixels.shape == (32, 2) and np.isfinite(pixels).all()
    from affordflow.sim.adl.camera import project

    with np.load(scene) as arrays:
        np.testing.assert_allclose(pixels, project(metres, arrays["K"], arrays["world_to_camera"]), atol=0.02)


def test_python_api_and_end_to_end_policy_without_affordance(ckpts, scene):
    with np.load(scene) as arrays:
        rgb = arrays["rgb"]
    pipeline = Pipeline.from_checkpoints(None, ckpts["e2e"])
    result = pipeline.predict(rgb, "comb my hair")
    assert result.primitive == "comb the hair" and result.heatmap is None and result.waypoints_px.shape == (32, 2)
    pipeline = Pipeline.from_checkpoints(ckpts["affordance"], ckpts["policy"])
    result = pipeline.predict(np.pad(rgb, ((0, 0), (8, 8), (0, 0))), "hang the towel")  # non-square: centre crop
    assert result.heatmap.shape == (SIZE // 2, SIZE // 2)


def test_bf16_affordance_agrees_with_fp32(ckpts, scene):
    import torch

    with np.load(scene) as arrays:
        rgb = arrays["rgb"]
    results = {}
    for precision in ("fp32", "bf16"):
        pipeline = Pipeline.from_checkpoints(ckpts["affordance"], ckpts["policy"], device="cpu", precision=precision)
        assert next(pipeline.affordance.parameters()).dtype == getattr(torch, {"fp32": "float32"}.get(precision, "bfloat16"))
        results[precision] = pipeline.predict(rgb, "wipe my nose", generator=torch.Generator().manual_seed(0))
    assert results["bf16"].heatmap.dtype == np.float32
    np.testing.assert_allclose(results["bf16"].heatmap, results["fp32"].heatmap, atol=2e-2)


def assert_one_line_error(code, stdout, err, *expected):
    assert code == 2 and stdout == "" and err.startswith("affordflow.predict: error: ") and "\n" not in err, err
    for text in expected:
        assert text in err, err


def test_bad_input_is_one_line_and_writes_nothing(ckpts, scene, tmp_path, capsys):
    import imageio.v2 as imageio

    out = tmp_path / "never.png"
    base = ["--affordance", ckpts["affordance"], "--policy", ckpts["policy"], "--out", out]
    text = tmp_path / "notes.png"
    text.write_text("not an image")
    assert_one_line_error(*run([*base, "--image", text, "--instruction", "I am hungry"], capsys), "not an image")
    tiny = tmp_path / "tiny.png"
    imageio.imwrite(tiny, np.zeros((4, 4, 3), np.uint8))
    assert_one_line_error(*run([*base, "--image", tiny, "--instruction", "I am hungry"], capsys), "patch")
    assert_one_line_error(*run([*base, "--scene", scene, "--instruction", "what is the weather"], capsys),
                          "closest primitives are")
    # checkpoints swapped
    swapped = ["--affordance", ckpts["policy"], "--policy", ckpts["affordance"], "--out", out]
    assert_one_line_error(*run([*swapped, "--scene", scene, "--instruction", "I am hungry"], capsys), "policy checkpoint")
    assert_one_line_error(*run(["--affordance", ckpts["policy"], "--policy", ckpts["policy"], "--out", out,
                                "--scene", scene, "--instruction", "I am hungry"], capsys), "affordance-model checkpoint")
    # an RGB-D policy with a depth map of another size
    rgb = tmp_path / "rgb.png"
    imageio.imwrite(rgb, np.zeros((SIZE, SIZE, 3), np.uint8))
    depth = tmp_path / "depth.npy"
    np.save(depth, np.ones((SIZE // 2, SIZE // 2), np.float32))
    assert_one_line_error(*run(["--affordance", ckpts["affordance"], "--policy", ckpts["policy_3d"], "--out", out,
                                "--image", rgb, "--depth", depth, "--instruction", "I am hungry"], capsys),
                          "same height and width")
    assert not out.exists()
    # an existing picture is not overwritten
    out.write_bytes(b"keep me")
    assert_one_line_error(*run([*base, "--scene", scene, "--instruction", "I am hungry"], capsys), "--overwrite")
    assert out.read_bytes() == b"keep me"
