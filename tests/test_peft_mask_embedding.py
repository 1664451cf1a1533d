"""The mask-embedding decoder head (affordflow/peft/mask_embedding.py): it starts as the patch
head, runs its U-Net once per distinct image with the same values and gradients as row by row,
trains, and reloads exactly."""

import lightning as L
import torch
import torch.nn.functional as F

from affordflow.peft import AffordanceModule
from affordflow.peft.mask_embedding import MaskEmbeddingHead

SIZE = 64
TINY = dict(model_size="tiny", pretrained=False, image_size=SIZE, patch_size=16)
TEXTS = ["sweep the trash", "comb the hair"]


def test_a_new_mask_embedding_decoder_predicts_what_the_patch_decoder_does():
    torch.manual_seed(0)
    model = AffordanceModule(method="pt_deep", decoder_upsample="mask_embedding", **TINY).eval()
    for parameter in model.decoder.to_pixels.parameters():  # a patch head that is not all zero
        torch.nn.init.normal_(parameter, std=0.1)
    images = torch.rand(2, 3, SIZE, SIZE)
    with_head = model(images, TEXTS)
    model.decoder.mask_embedding = None
    assert torch.equal(with_head, model(images, TEXTS))


def test_the_unet_runs_once_per_distinct_image_with_the_values_and_gradients_of_row_by_row():
    torch.manual_seed(0)
    head = MaskEmbeddingHead(decoder_width=8)
    torch.nn.init.normal_(head.to_query.weight)
    scenes = torch.randn(2, 3, SIZE, SIZE)
    pixels = scenes[[0, 1, 0, 0, 1]]  # five (scene, task) rows of two scenes
    decoded = torch.randn(5, 16, 8)
    sizes = []
    hook = head.pixel_net.register_forward_hook(lambda module, args, out: sizes.append(len(args[0])))
    shared = head(decoded, pixels)
    shared.square().sum().backward()
    hook.remove()
    assert sizes == [2] and shared.shape == (5, SIZE, SIZE)
    shared_grads = [p.grad.clone() for p in head.parameters()]
    head.zero_grad()
    row_by_row = torch.cat([head(decoded[i : i + 1], pixels[i : i + 1]) for i in range(5)])
    row_by_row.square().sum().backward()
    # equal up to the summation order of batched convolutions
    torch.testing.assert_close(shared, row_by_row, atol=1e-5 * row_by_row.abs().max().item(), rtol=1e-4)
    for grad, p in zip(shared_grads, head.parameters()):
        torch.testing.assert_close(grad, p.grad, atol=1e-4 * grad.abs().max().item(), rtol=1e-3)


def test_tiny_pt_deep_with_the_mask_embedding_decoder_trains_and_reloads(tmp_path):
    torch.manual_seed(0)
    model = AffordanceModule(method="pt_deep", decoder_upsample="mask_embedding", **TINY)
    images, target = torch.rand(2, 3, SIZE, SIZE), torch.zeros(2, SIZE, SIZE)
    target[0, 20:24, 36:40] = 1.0  # blobs smaller than a patch
    target[1, 44:48, 8:12] = 1.0
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=3e-3)
    before = F.mse_loss(model.predict_heatmap(images, TEXTS), target).item()
    for _ in range(60):
        loss = F.mse_loss(model(images, TEXTS), target)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert F.mse_loss(model.predict_heatmap(images, TEXTS), target).item() < 0.5 * before
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.decoder.mask_embedding.pixel_net.parameters())

    trainer = L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, max_steps=0)
    trainer.strategy.connect(model)
    path = tmp_path / "mask_embedding.ckpt"
    trainer.save_checkpoint(path)
    reloaded = AffordanceModule.load_from_checkpoint(path, map_location="cpu")
    assert reloaded.hparams.decoder_upsample == "mask_embedding"
    assert torch.equal(reloaded.predict_heatmap(images, TEXTS), model.predict_heatmap(images, TEXTS))
