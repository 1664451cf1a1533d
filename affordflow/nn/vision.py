"""Vision building blocks for the image observation encoder.

- `ResNet18GroupNorm`: torchvision's ResNet-18 trunk (conv1 .. layer4) with every
  BatchNorm replaced by GroupNorm (channels // 16 groups), because BatchNorm statistics
  interact badly with EMA weights and small per-step batches in policy learning
  (Diffusion Policy, Sec. 3.3). The first conv takes any number of input channels.
- `SpatialSoftmax`: keypoint pooling that replaces global average pooling; it keeps
  *where* features fire, which matters for manipulation.
- `random_crop` / `center_crop`: the crop augmentation used in training / evaluation.
- `load_resnet18_weights`: ImageNet weights by torchvision name or from a local
  torchvision-format state_dict file, adapted to GroupNorm and extra input channels.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import torch
from torch import nn
from torchvision.models import ResNet18_Weights, resnet18

# ImageNet RGB statistics used by torchvision's pretrained weights
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
RESNET18_OUT_CHANNELS = 512


def group_norm(num_channels: int) -> nn.GroupNorm:
    """GroupNorm with 16 channels per group, the replacement for BatchNorm2d."""
    return nn.GroupNorm(num_channels // 16, num_channels)


class ResNet18GroupNorm(nn.Module):
    """(N, in_channels, H, W) -> (N, 512, ceil(H/32), ceil(W/32)).

    The submodules keep torchvision's names (conv1, bn1, layer1, ...) so torchvision
    state_dicts load by key; `bn*` are GroupNorm layers here.
    """

    def __init__(self, in_channels: int = 3):
        super().__init__()
        tv = resnet18(weights=None, norm_layer=group_norm)
        if in_channels != 3:
            tv.conv1 = nn.Conv2d(in_channels, 64, kernel_size=7, stride=2, padding=3, bias=False)
        self.in_channels = in_channels
        self.conv1, self.bn1, self.relu, self.maxpool = tv.conv1, tv.bn1, tv.relu, tv.maxpool
        self.layer1, self.layer2, self.layer3, self.layer4 = tv.layer1, tv.layer2, tv.layer3, tv.layer4

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


def resnet18_feature_size(pixels: int) -> int:
    """Side length of ResNet-18's layer4 output for an input side of `pixels`.

    Five stride-2 stages (conv1, maxpool, layer2..4), each mapping n -> (n - 1) // 2 + 1.
    """
    for _ in range(5):
        pixels = (pixels - 1) // 2 + 1
    return pixels


class SpatialSoftmax(nn.Module):
    """(N, C, h, w) -> (N, 2 * num_keypoints): expected (x, y) in [-1, 1] of each keypoint map.

    A 1x1 conv turns the features into `num_keypoints` maps; a softmax over the h*w
    positions turns each map into a distribution whose mean position is the keypoint.
    """

    def __init__(self, in_channels: int, num_keypoints: int = 32):
        super().__init__()
        self.num_keypoints = num_keypoints
        self.keypoint_conv = nn.Conv2d(in_channels, num_keypoints, kernel_size=1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        maps = self.keypoint_conv(features)
        n, k, h, w = maps.shape
        attention = maps.flatten(2).softmax(dim=-1)  # (N, K, h*w)
        ys, xs = torch.meshgrid(
            torch.linspace(-1.0, 1.0, h, device=maps.device, dtype=maps.dtype),
            torch.linspace(-1.0, 1.0, w, device=maps.device, dtype=maps.dtype),
            indexing="ij",
        )
        grid = torch.stack([xs.flatten(), ys.flatten()], dim=-1)  # (h*w, 2)
        return (attention @ grid).reshape(n, 2 * k)


def center_crop(images: torch.Tensor, crop_hw: tuple[int, int]) -> torch.Tensor:
    """(N, C, H, W) -> (N, C, h, w), the same centred window for every image."""
    h, w = crop_hw
    top = (images.shape[-2] - h) // 2
    left = (images.shape[-1] - w) // 2
    return images[..., top : top + h, left : left + w]


def random_crop(images: torch.Tensor, crop_hw: tuple[int, int]) -> torch.Tensor:
    """(N, C, H, W) -> (N, C, h, w), an independent uniformly placed window per image."""
    n, _, height, width = images.shape
    h, w = crop_hw
    top = torch.randint(0, height - h + 1, (n,), device=images.device)
    left = torch.randint(0, width - w + 1, (n,), device=images.device)
    rows = (top[:, None] + torch.arange(h, device=images.device))[:, :, None]  # (N, h, 1)
    cols = (left[:, None] + torch.arange(w, device=images.device))[:, None, :]  # (N, 1, w)
    batch = torch.arange(n, device=images.device)[:, None, None]
    # advanced indexing on dims 0, 2, 3 puts the channel axis last: (N, h, w, C)
    return images.permute(0, 2, 3, 1)[batch, rows, cols].permute(0, 3, 1, 2)


def read_state_dict(weights_path: str | Path) -> dict[str, torch.Tensor]:
    """Load a torchvision-format ResNet-18 state_dict saved with torch.save."""
    path = Path(weights_path).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"ResNet-18 weights_path {str(path)!r} does not exist; give a torch.save'd state_dict file")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, Mapping) or "conv1.weight" not in state:
        raise ValueError(
            f"{str(path)!r} is not a torchvision ResNet-18 state_dict (no 'conv1.weight' key); "
            "save one with torch.save(torchvision.models.resnet18(...).state_dict(), path)"
        )
    return dict(state)


def imagenet_state_dict() -> dict[str, torch.Tensor]:
    """torchvision's ImageNet ResNet-18 weights (downloads into the torch hub cache once)."""
    try:
        return ResNet18_Weights.IMAGENET1K_V1.get_state_dict(progress=False)
    except Exception as error:  # no network, proxy, corrupted cache, ...
        raise RuntimeError(
            "could not get torchvision's ImageNet ResNet-18 weights (ResNet18_Weights.IMAGENET1K_V1); "
            "without internet, download resnet18-f37072fd.pth elsewhere and pass it as weights_path"
        ) from error


def load_resnet18_weights(model: ResNet18GroupNorm, state: Mapping[str, torch.Tensor]) -> None:
    """Copy a torchvision ResNet-18 state_dict into `model`.

    - BatchNorm running statistics and the classifier `fc.*` are dropped (GroupNorm has
      no statistics, the classifier is replaced by keypoint pooling); BatchNorm's affine
      weight and bias are loaded into the GroupNorm affine parameters.
    - conv1 with more than 3 input channels: the RGB filters are copied to the first 3
      channels and every extra channel (depth, affordance heatmaps) gets the mean of the
      RGB filters, so an extra channel starts out seen like a grey image. With fewer than
      3 channels the first channels' filters are copied.
    """
    dropped_suffixes = ("running_mean", "running_var", "num_batches_tracked")
    state = {k: v for k, v in state.items() if not k.startswith("fc.") and not k.endswith(dropped_suffixes)}
    rgb = state["conv1.weight"]
    channels = model.in_channels
    if channels != rgb.shape[1]:
        if channels <= rgb.shape[1]:
            state["conv1.weight"] = rgb[:, :channels].clone()
        else:
            extra = rgb.mean(dim=1, keepdim=True).expand(-1, channels - rgb.shape[1], -1, -1)
            state["conv1.weight"] = torch.cat([rgb, extra], dim=1)
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise ValueError(
            f"ResNet-18 state_dict does not match torchvision's resnet18: missing keys {missing}, "
            f"unexpected keys {unexpected}"
        )


def normalize_imagenet_rgb(images: torch.Tensor) -> torch.Tensor:
    """Standardize the first 3 (RGB) channels of (N, C, H, W) with ImageNet statistics; extra channels pass."""
    mean = torch.tensor(IMAGENET_MEAN, device=images.device, dtype=images.dtype).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=images.device, dtype=images.dtype).view(1, 3, 1, 1)
    return torch.cat([(images[:, :3] - mean) / std, images[:, 3:]], dim=1)


class ResNetKeypointEncoder(nn.Module):
    """One image stream: (N, C, H, W) in [0, 1] -> (N, feature_dim).

    crop (random in training, centre in eval) -> optional ImageNet normalization ->
    ResNet-18 (GroupNorm) -> spatial softmax -> linear.
    """

    def __init__(
        self,
        in_channels: int,
        image_hw: tuple[int, int],
        crop_hw: tuple[int, int] | None,
        feature_dim: int = 64,
        num_keypoints: int = 32,
        imagenet_norm: bool = False,
        weights: Mapping[str, torch.Tensor] | None = None,
    ):
        super().__init__()
        if crop_hw is not None and (crop_hw[0] > image_hw[0] or crop_hw[1] > image_hw[1] or min(crop_hw) < 1):
            raise ValueError(f"crop_shape {list(crop_hw)} must fit inside the image size {list(image_hw)}")
        pooled_hw = crop_hw if crop_hw is not None else image_hw
        if min(resnet18_feature_size(n) for n in pooled_hw) < 2:
            raise ValueError(
                f"the (cropped) image is {list(pooled_hw)} pixels, which ResNet-18 reduces to a 1x1 feature map "
                "where spatial-softmax keypoints carry no information; images (after crop_shape) must be at "
                "least 33x33 pixels"
            )
        if imagenet_norm and in_channels < 3:
            raise ValueError(f"imagenet_norm needs RGB as the first 3 channels, but the image has {in_channels}")
        self.in_channels = in_channels
        self.crop_hw = crop_hw
        self.imagenet_norm = imagenet_norm
        self.backbone = ResNet18GroupNorm(in_channels)
        if weights is not None:
            load_resnet18_weights(self.backbone, weights)
        self.pool = SpatialSoftmax(RESNET18_OUT_CHANNELS, num_keypoints)
        self.head = nn.Linear(2 * num_keypoints, feature_dim)
        self.output_dim = feature_dim

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if self.crop_hw is not None:
            images = random_crop(images, self.crop_hw) if self.training else center_crop(images, self.crop_hw)
        if self.imagenet_norm:
            images = normalize_imagenet_rgb(images)
        return self.head(self.pool(self.backbone(images)))
