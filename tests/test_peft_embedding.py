"""The t-SNE embedding is of image tokens only: prompt/text tokens would separate the tasks
whatever the ViT learned."""

import torch

from affordflow.peft import AffordanceModule


def test_embedding_ignores_text_when_the_vision_tokens_do():
    torch.manual_seed(0)
    # decoder_only: the frozen ViT never sees the text, so its image tokens do not depend on it
    model = AffordanceModule(method="decoder_only", model_size="tiny", pretrained=False, image_size=32,
                             patch_size=8).eval()
    image = torch.rand(1, 3, 32, 32).repeat(2, 1, 1, 1)
    with torch.no_grad():
        features = model.features(image, ["hang the towel", "brush the teeth"])
    assert not torch.equal(features.tokens[0], features.tokens[1])  # the text tokens differ by task
    embedding = model.pooled_embedding(features)
    assert torch.equal(embedding[0], embedding[1])
