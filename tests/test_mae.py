"""MAE pretraining: masking, the loss falling on a few generated ADL renders, and its
checkpoint loading as an affordance model's `vit_checkpoint`."""

import lightning as L
import pytest
import torch

from affordflow.datamodules.adl.images import ADLImagesDataModule
from affordflow.peft import AffordanceModule
from affordflow.pretrain import MAEPretrainModule
from affordflow.pretrain.mae import patchify, unpatchify
from affordflow.sim.adl.generate import generate_dataset

SIZE = 32
ARCH = dict(patch_size=8, vit_width=32, vit_depth=2, vit_heads=2)


@pytest.fixture(scope="module")
def adl_dir(tmp_path_factory):
    return str(generate_dataset(tmp_path_factory.mktemp("adl") / "data", num_scenes=5, image_size=SIZE, progress=False))


def _mae(**kwargs):
    return MAEPretrainModule(image_size=SIZE, decoder_width=32, decoder_depth=1, decoder_heads=2, **ARCH, **kwargs)


def test_patchify_round_trip():
    images = torch.rand(2, 3, SIZE, SIZE)
    patches = patchify(images, 8)
    assert patches.shape == (2, 16, 8 * 8 * 3)
    assert torch.equal(patches[0, 1].reshape(8, 8, 3).permute(2, 0, 1), images[0, :, :8, 8:16])
    assert torch.equal(unpatchify(patches, 8), images)


def test_hidden_patches_do_not_reach_the_encoder():
    torch.manual_seed(0)
    model = _mae().eval()
    images = torch.rand(2, 3, SIZE, SIZE)
    keep = model.random_keep(2, 16)
    assert keep.shape == (2, 4)  # 75 % of 16 patches hidden
    changed = patchify(images, 8).clone()
    hidden = torch.ones(2, 16, dtype=torch.bool)
    hidden.scatter_(1, keep, False)
    changed[hidden] = torch.rand(int(hidden.sum()), changed.shape[-1])
    with torch.no_grad():
        a = model(images, keep)["prediction"]
        b = model(unpatchify(changed, 8), keep)["prediction"]
        out = model(images, keep)
    assert torch.allclose(a, b)
    assert torch.equal(out["mask"].bool(), hidden)


def test_images_datamodule_uses_the_affordance_split(adl_dir):
    from affordflow.datamodules.adl import ADLAffordanceDataModule

    images = ADLImagesDataModule(data_dir=adl_dir, image_size=SIZE, batch_size=2, val_fraction=0.2)
    affordance = ADLAffordanceDataModule(data_dir=adl_dir, image_size=SIZE, batch_size=2, val_fraction=0.2)
    images.setup("fit")
    affordance.setup("fit")
    assert images.train_set.scene_ids == sorted({s for s, _ in affordance.train_set.items})
    assert images.val_set.scene_ids == sorted({s for s, _ in affordance.val_set.items})
    assert next(iter(images.train_dataloader()))["image"].shape == (2, 3, SIZE, SIZE)


def test_loss_falls_and_the_checkpoint_loads_as_vit_checkpoint(adl_dir, tmp_path):
    torch.manual_seed(0)
    data = ADLImagesDataModule(data_dir=adl_dir, image_size=SIZE, batch_size=4, val_fraction=0.2, flip_probability=0.0)
    data.setup("fit")
    images = next(iter(data.train_dataloader()))["image"]
    model = _mae(lr=3e-3, warmup_steps=0, max_lr_steps=10**6)
    optimizer = model.configure_optimizers()["optimizer"]
    keep = model.random_keep(len(images), 16)  # a fixed mask: the loss of the same task falls
    with torch.no_grad():
        before = model(images, keep)["loss"].item()
    for _ in range(40):
        optimizer.zero_grad()
        model(images)["loss"].backward()
        optimizer.step()
    with torch.no_grad():
        after = model(images, keep)["loss"].item()
    assert after < 0.7 * before, (before, after)

    trainer = L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu")
    trainer.strategy.connect(model)
    trainer.save_checkpoint(tmp_path / "mae.ckpt")
    affordance = AffordanceModule(method="pt_deep", model_size="tiny", pretrained=False, image_size=SIZE,
                                  vit_checkpoint=str(tmp_path / "mae.ckpt"), **ARCH)
    expected = model.encoder.state_dict()
    for key, value in affordance.method.vit.state_dict().items():
        assert torch.equal(value, expected[key]), key
    with pytest.raises(ValueError, match="does not match"):  # another architecture: named mismatch
        AffordanceModule(method="pt_deep", model_size="tiny", pretrained=False, image_size=SIZE,
                         vit_checkpoint=str(tmp_path / "mae.ckpt"), patch_size=8)
