"""Training the affordance model on generated ADL scenes: a tiny PT-deep overfits a few
samples, and a Lightning run logs parameter counts and metrics, saves media and reloads
from its checkpoint alone."""

import csv

import lightning as L
import pytest
import torch
from lightning.pytorch.loggers import CSVLogger

from affordflow.callbacks.heatmaps import AffordanceHeatmapCallback
from affordflow.datamodules.adl import ADLAffordanceDataModule
from affordflow.sim.adl.generate import generate_dataset
from affordflow.peft import AffordanceModule


SIZE = 64
TINY = dict(model_size="tiny", pretrained=False, image_size=SIZE)


@pytest.fixture(scope="module")
def adl_dir(tmp_path_factory):
    return str(generate_dataset(tmp_path_factory.mktemp("adl") / "data", num_scenes=4, image_size=SIZE, progress=False))


def _datamodule(adl_dir, batch_size):
    return ADLAffordanceDataModule(data_dir=adl_dir, image_size=SIZE, batch_size=batch_size, val_fraction=0.25)


def test_tiny_pt_deep_overfits_a_few_adl_samples(adl_dir):
    torch.manual_seed(0)
    datamodule = _datamodule(adl_dir, batch_size=6)
    datamodule.setup("fit")
    batch = next(iter(datamodule.val_dataloader()))  # one scene, six different task prompts
    model = AffordanceModule(method="pt_deep", **TINY)
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)

    def heatmap_error():
        return torch.nn.functional.mse_loss(model.predict_heatmap(batch["image"], batch["text"]), batch["heatmap"])

    untrained = heatmap_error().item()  # the zero map (zero-initialised head): the best constant guess
    for _ in range(100):
        loss = torch.nn.functional.mse_loss(model(batch["image"], batch["text"]), batch["heatmap"])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    trained = heatmap_error().item()
    assert trained < 0.2 * untrained, (untrained, trained)


def test_lightning_run_logs_counts_saves_media_and_reloads(adl_dir, tmp_path):
    torch.manual_seed(0)
    vit_file = tmp_path / "vit.pth"  # weights from a local file, deleted before reloading below
    torch.save(AffordanceModule(method="pt_deep", **TINY).method.vit.state_dict(), vit_file)
    model = AffordanceModule(method="pt_deep", warmup_steps=2, lr_decay_steps=100, centre_error_per_batch=2,
                             vit_checkpoint=str(vit_file), **TINY)
    callback = AffordanceHeatmapCallback(num_images=2)
    trainer = L.Trainer(
        max_steps=2, limit_train_batches=2, limit_val_batches=2, num_sanity_val_steps=0,
        logger=CSVLogger(tmp_path), callbacks=[callback], enable_progress_bar=False,
        enable_model_summary=False, default_root_dir=tmp_path, accelerator="cpu",
    )
    trainer.fit(model, datamodule=_datamodule(adl_dir, batch_size=4))

    names = sorted(path.name for path in callback.saved_paths)
    assert names == ["overlays_epoch0.png", "tsne_epoch0.png"] and all(p.stat().st_size > 0 for p in callback.saved_paths)
    with open(tmp_path / "lightning_logs" / "version_0" / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    assert any(row.get("model/trainable_params") == str(trainable) for row in rows)
    assert any(row.get("val/heatmap_mse") for row in rows) and any(row.get("val/centre_error_px") for row in rows)

    checkpoint = tmp_path / "model.ckpt"
    trainer.save_checkpoint(checkpoint)
    vit_file.unlink()  # the checkpoint alone must be enough
    reloaded = AffordanceModule.load_from_checkpoint(checkpoint)
    images, texts = torch.rand(2, 3, SIZE, SIZE), ["wipe the nose", "feed the human"]
    model.train()
    torch.testing.assert_close(reloaded.predict_heatmap(images, texts), model.predict_heatmap(images, texts))
    assert model.training, "predict_heatmap must restore the training mode it found"


def test_focal_loss_rewards_sharp_correct_peaks_and_trains_the_module(adl_dir):
    from affordflow.peft.losses import focal_heatmap_loss, peak_mask

    yy, xx = torch.meshgrid(torch.arange(32.0), torch.arange(32.0), indexing="ij")
    blob = lambda u, v, s: torch.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * s**2))[None]  # noqa: E731
    target = blob(8, 20, 2) + blob(25, 6, 2)
    assert peak_mask(target).sum() == 2 and peak_mask(target)[0, 20, 8] and peak_mask(target)[0, 6, 25]
    logit = lambda p: torch.logit(p.clamp(1e-4, 1 - 1e-4))  # noqa: E731
    sharp, blurry, wrong = blob(8, 20, 2) + blob(25, 6, 2), (blob(8, 20, 6) + blob(25, 6, 6)) / 2, blob(16, 16, 2)
    losses = [focal_heatmap_loss(logit(p), target).item() for p in (sharp, blurry, wrong)]
    assert losses[0] < losses[1] < losses[2], losses

    torch.manual_seed(0)
    datamodule = _datamodule(adl_dir, batch_size=6)
    datamodule.setup("fit")
    batch = next(iter(datamodule.val_dataloader()))
    model = AffordanceModule(method="pt_deep", loss="focal", **TINY)
    heatmap = model.predict_heatmap(batch["image"], batch["text"])
    assert heatmap.min() >= 0 and heatmap.max() <= 1 and heatmap.mean() < 0.02  # sigmoid of the -4.6 bias
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    losses = []
    for _ in range(80):
        loss = model.training_step(batch, 0)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0], losses
    with pytest.raises(ValueError, match="loss must be one of"):
        AffordanceModule(method="pt_deep", loss="l1", **TINY)


@pytest.mark.parametrize("method", ["pt_deep", "decoder_only"])
def test_method_lr_scale_puts_the_method_parameters_in_their_own_group(method):
    model = AffordanceModule(method=method, lr=1e-3, method_lr_scale=0.1, **TINY)
    optimizer = model.configure_optimizers()["optimizer"]
    method_ids = {id(p) for p in model.method.parameters() if p.requires_grad}
    # initial_lr: the peak, before the warmup factor the scheduler applies at once
    lr_of = {id(p): group["initial_lr"] for group in optimizer.param_groups for p in group["params"]}
    trainable = [p for p in model.parameters() if p.requires_grad]
    assert sorted(lr_of) == sorted(id(p) for p in trainable)  # every trainable weight, once
    for p in trainable:
        assert lr_of[id(p)] == pytest.approx(1e-4 if id(p) in method_ids else 1e-3)
    assert method_ids and all(id(p) not in method_ids for p in model.decoder.parameters())


def test_method_lr_scale_rejects_a_non_positive_value():
    with pytest.raises(ValueError, match="method_lr_scale must be a positive number"):
        AffordanceModule(method="pt_deep", method_lr_scale=0, **TINY)
