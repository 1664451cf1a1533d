"""The image-guided decoder head (affordflow/peft/upsample.py): it starts as the patch head,
reads the image at full resolution and locally, trains, and reloads exactly."""

import pytest
import torch

from affordflow.peft import AffordanceModule
from affordflow.peft.upsample import ImageGuidedUpsampler

SIZE = 64
TINY = dict(model_size="tiny", pretrained=False, image_size=SIZE, patch_size=16)
TEXTS = ["sweep the trash", "comb the hair"]


def test_a_new_image_guided_decoder_predicts_what_the_patch_decoder_does():
    torch.manual_seed(0)
    model = AffordanceModule(method="pt_deep", decoder_upsample="image_guided", **TINY).eval()
    for parameter in model.decoder.to_pixels.parameters():  # a patch head that is not all zero
        torch.nn.init.normal_(parameter, std=0.1)
    images = torch.rand(2, 3, SIZE, SIZE)
    guided = model(images, TEXTS)
    model.decoder.image_guided = None
    assert torch.equal(guided, model(images, TEXTS))


def test_the_map_follows_single_pixels_within_the_receptive_field():
    torch.manual_seed(0)
    head = ImageGuidedUpsampler(decoder_width=8).eval()
    torch.nn.init.normal_(head.to_query.weight)
    torch.nn.init.normal_(head.to_query.bias)
    decoded = torch.randn(1, 16, 8)  # a 4x4 patch grid
    blank = torch.zeros(1, 3, SIZE, SIZE)
    dotted = blank.clone()
    dotted[0, :, 21, 37] = 2.0  # one pixel inside a 16-px patch
    with torch.no_grad():
        change = (head(decoded, dotted, 4) - head(decoded, blank, 4))[0].abs()
    rows, cols = torch.nonzero(change > 1e-6, as_tuple=True)
    assert len(rows) > 1  # the change is resolved below the patch size ...
    # ... and confined to the receptive field around the pixel (at most 5 px either side)
    assert rows.min() >= 21 - 5 and rows.max() <= 21 + 5 and cols.min() >= 37 - 5 and cols.max() <= 37 + 5


def test_tiny_pt_deep_with_the_image_guided_decoder_trains_and_reloads(tmp_path):
    torch.manual_seed(0)
    model = AffordanceModule(method="pt_deep", decoder_upsample="image_guided", **TINY)
    images, target = torch.rand(2, 3, SIZE, SIZE), torch.zeros(2, SIZE, SIZE)
    target[0, 20:24, 36:40] = 1.0  # a blob smaller than a patch
    target[1, 44:48, 8:12] = 1.0
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=3e-3)
    before = torch.nn.functional.mse_loss(model.predict_heatmap(images, TEXTS), target).item()
    for _ in range(60):
        loss = torch.nn.functional.mse_loss(model(images, TEXTS), target)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert torch.nn.functional.mse_loss(model.predict_heatmap(images, TEXTS), target).item() < 0.5 * before
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.decoder.image_guided.fine.parameters())

    import lightning as L

    trainer = L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, max_steps=0)
    trainer.strategy.connect(model)
    path = tmp_path / "guided.ckpt"
    trainer.save_checkpoint(path)
    reloaded = AffordanceModule.load_from_checkpoint(path, map_location="cpu")
    assert reloaded.hparams.decoder_upsample == "image_guided"
    assert torch.equal(reloaded.predict_heatmap(images, TEXTS), model.predict_heatmap(images, TEXTS))


def test_an_unknown_upsample_choice_is_named():
    with pytest.raises(ValueError, match=r"decoder upsample must be one of \('patch', 'image_guided', 'mask_embedding'\); got 'bilinear'"):
        AffordanceModule(method="pt_deep", decoder_upsample="bilinear", **TINY)
