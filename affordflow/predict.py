"""The unified pipeline: an instruction and an RGB(-D) image -> affordance heatmap -> trajectory.

    python -m affordflow.predict --affordance A.ckpt --policy P.ckpt --scene scene_00012.npz \\
        --instruction "I am hungry" [--num_steps 1] --out overlay.png
    python -m affordflow.predict --affordance A.ckpt --policy P.ckpt --image rgb.png [--depth depth.npy] ...

The paper's Fig. 1: the instruction is mapped to a task primitive (refusing what maps to
none), the affordance model predicts the primitive's heatmap at its own image size, the
heatmap is resized to the policy's image size and stacked with the image (and depth) as
the policy was trained, and the policy samples the trajectory (2D pixels, or 3D metres
projected with the camera for the picture). The command writes an overlay picture and
prints one JSON line: the primitive, the waypoints, and milliseconds per stage.

Python API (the CLI wraps it):

    pipeline = Pipeline.from_checkpoints("affordance.ckpt", "policy.ckpt")
    result = pipeline.predict(rgb, "I am hungry", depth=None, num_steps=1)
    result.primitive, result.heatmap, result.waypoints_px, result.waypoints_m, result.ms

Images are (H, W, 3) uint8 or float in [0, 1]; a non-square image is centre-cropped to a
square (the models were trained on square images). A policy trained on the end-to-end
variant (RGB + task id, no heatmap) needs no affordance model. Bad input is one line and
exit code 2, and nothing is written.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from affordflow.checkpoints import read_checkpoint
from affordflow.conventions import TASK_ID_KEY
from affordflow.errors import ArgumentParser, UserError, run_cli


@dataclass
class PolicyInput:
    """What a trained ADL policy observes, read from its checkpoint."""

    image_size: int
    modality: str  # rgb | rgbd
    heatmaps: str  # none | sum | parts
    trajectory_space: str  # 2d | 3d
    include_task_id: bool

    @classmethod
    def from_checkpoint(cls, checkpoint: dict, path: Path) -> "PolicyInput":
        data = checkpoint.get("datamodule_hyper_parameters") or {}
        missing = [k for k in ("image_size", "modality", "heatmaps", "trajectory_space") if k not in data]
        if missing:
            raise UserError(f"{path} was not trained on ADL data (no {missing} in its datamodule settings); "
                            "predict needs a policy trained with affordflow.datamodules.adl.ADLPolicyDataModule")
        return cls(int(data["image_size"]), data["modality"], data["heatmaps"], data["trajectory_space"],
                   bool(data.get("include_task_id", False)))


@dataclass
class Prediction:
    instruction: str
    primitive: str
    heatmap: np.ndarray | None  # (S_a, S_a) at the affordance model's size, None end to end
    waypoints_px: np.ndarray  # (W, 2) pixels of the input image (projected for 3D)
    waypoints_m: np.ndarray | None  # (W, 3) metres, world frame, for 3D policies
    ms: dict[str, float] = field(default_factory=dict)

    def as_json(self) -> dict:
        out = {"instruction": self.instruction, "primitive": self.primitive,
               "waypoints_px": np.round(self.waypoints_px, 2).tolist(), "ms": {k: round(v, 2) for k, v in self.ms.items()}}
        if self.waypoints_m is not None:
            out["waypoints_m"] = np.round(self.waypoints_m, 4).tolist()
        return out


def square_image(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) -> the centred (S, S, 3) square crop, float32 in [0, 1]."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise UserError(f"the image must be (H, W, 3) RGB, got shape {image.shape}")
    image = image[..., :3]
    image = image.astype(np.float32) / 255.0 if image.dtype == np.uint8 else image.astype(np.float32)
    h, w = image.shape[:2]
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    return image[top : top + side, left : left + side]


def check_depth(depth: np.ndarray, image: np.ndarray) -> None:
    if np.asarray(depth).shape != np.asarray(image).shape[:2]:
        raise UserError(f"the depth map is {np.asarray(depth).shape}, the image {np.asarray(image).shape[:2]}: "
                        "they must have the same height and width")


def resize(x: torch.Tensor, size: int, mode: str = "bilinear") -> torch.Tensor:
    """(B, C, S, S) -> (B, C, size, size)."""
    if x.shape[-1] == size:
        return x
    if mode == "nearest":
        return F.interpolate(x, size=(size, size), mode="nearest")
    return F.interpolate(x, size=(size, size), mode=mode, antialias=True, align_corners=False)


#: what the affordance model can run in (`Pipeline(precision=...)`, `--precision`)
PRECISIONS = ("fp32", "bf16")


class Pipeline:
    """An affordance model and an ADL policy joined: (image, instruction) -> trajectory."""

    def __init__(self, affordance, policy, policy_input: PolicyInput, device: str = "cpu", precision: str = "fp32"):
        if precision not in PRECISIONS:
            raise UserError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        self.affordance, self.policy, self.input, self.device = affordance, policy, policy_input, device
        # bf16: the affordance model's weights themselves in bf16, read directly by the kernels
        # (half the bytes of the ViT per call); the policy has its own `inference_precision`
        self.affordance_dtype = torch.bfloat16 if precision == "bf16" else torch.float32
        if affordance is not None:
            affordance.to(self.affordance_dtype)
        if policy_input.heatmaps == "parts":
            raise UserError("this policy reads ordered per-part heatmaps, which the affordance model does not predict; "
                            "use a policy trained with heatmaps: sum (configs/adl_flow.yaml and its deltas)")
        if policy_input.heatmaps == "sum" and affordance is None:
            raise UserError("this policy reads an affordance heatmap: pass --affordance <affordance checkpoint>")

    @classmethod
    def from_checkpoints(cls, affordance_ckpt: str | Path | None, policy_ckpt: str | Path,
                         device: str | None = None, precision: str = "fp32") -> "Pipeline":
        from affordflow.peft.module import AffordanceModule
        from affordflow.policies import Policy

        device = device or ("cuda" if torch.cuda.is_available() else "cpu")
        policy_ckpt = Path(policy_ckpt)
        checkpoint = read_checkpoint(policy_ckpt, expect=Policy)
        policy_input = PolicyInput.from_checkpoint(checkpoint, policy_ckpt)
        affordance = None
        if affordance_ckpt is not None:
            read_checkpoint(affordance_ckpt, expect=AffordanceModule)
            affordance = AffordanceModule.load_from_checkpoint(str(affordance_ckpt), map_location=device).eval()
        policy = Policy.load_from_checkpoint(str(policy_ckpt), map_location=device).eval()
        return cls(affordance, policy, policy_input, device, precision)

    @property
    def min_image_size(self) -> int:
        """One patch of the affordance ViT (and at least 16 pixels)."""
        if self.affordance is None:
            return 16
        return max(16, int(self.affordance.method.vit.patch_embed.patch_size[0]))

    @torch.no_grad()
    def predict(self, image: np.ndarray, instruction: str, depth: np.ndarray | None = None,
                num_steps: int | None = None, generator: torch.Generator | None = None) -> Prediction:
        from affordflow.datamodules.adl import map_instruction
        from affordflow.datamodules.adl.storage import DEPTH_MAX_M
        from affordflow.sim.adl.tasks import TASKS

        rgb = square_image(image)
        if rgb.shape[0] < self.min_image_size:
            raise UserError(f"the image is {rgb.shape[1]}x{rgb.shape[0]} pixels, smaller than one "
                            f"{self.min_image_size}-pixel patch of the affordance model")
        if self.input.modality == "rgbd":
            if depth is None:
                raise UserError("this policy reads RGB-D: pass --depth <metric depth .npy> of the image's size")
            check_depth(depth, image)
        ms: dict[str, float] = {}
        start = time.perf_counter()
        try:
            primitive = map_instruction(instruction)
        except ValueError as error:
            raise UserError(str(error)) from error
        ms["instruction"] = 1000 * (time.perf_counter() - start)

        size = self.input.image_size
        image_t = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].to(self.device)
        channels = [resize(image_t, size).clamp(0, 1)]
        if self.input.modality == "rgbd":
            depth_t = torch.from_numpy(np.asarray(depth, dtype=np.float32))[None, None]
            side = min(depth_t.shape[-2:])
            top, left = (depth_t.shape[-2] - side) // 2, (depth_t.shape[-1] - side) // 2
            depth_t = depth_t[..., top : top + side, left : left + side]
            channels.append((resize(depth_t, size, mode="nearest") / DEPTH_MAX_M).clamp(0, 1).to(self.device))
        heatmap = None
        if self.input.heatmaps == "sum":
            start = time.perf_counter()
            affordance_size = int(self.affordance.image_size)
            affordance_image = resize(image_t, affordance_size).clamp(0, 1).to(self.affordance_dtype)
            heatmap_t = self.affordance(affordance_image, [primitive]).float()  # eval mode, no grad (above)
            ms["affordance"] = 1000 * (time.perf_counter() - start)
            heatmap = heatmap_t[0].clamp(0, 1).cpu().numpy()
            channels.append(resize(heatmap_t[:, None], size).clamp(0, 1))
        obs = {"image": torch.cat(channels, dim=1)[:, None]}  # (1, To = 1, C, S, S)
        if self.input.include_task_id:
            obs[TASK_ID_KEY] = torch.tensor([[TASKS.index(primitive)]], device=self.device)

        start = time.perf_counter()
        chunk = self.policy.predict_chunk(obs, num_steps=num_steps, generator=generator)[0].float().cpu().numpy()
        ms["policy"] = 1000 * (time.perf_counter() - start)
        ms["total"] = sum(ms.values())
        scale = rgb.shape[0] / size  # policy pixels -> pixels of the (cropped) input image
        if self.input.trajectory_space == "2d":
            return Prediction(instruction, primitive, heatmap, chunk * scale, None, ms)
        return Prediction(instruction, primitive, heatmap, np.full((len(chunk), 2), np.nan), chunk, ms)


def project_waypoints(prediction: Prediction, K: np.ndarray, world_to_camera: np.ndarray) -> None:
    """Fill the pixel waypoints of a 3D prediction with the camera (intrinsics at the image's size)."""
    from affordflow.sim.adl.camera import project

    prediction.waypoints_px = project(prediction.waypoints_m, K, world_to_camera)


def draw_overlay(rgb: np.ndarray, prediction: Prediction, path: Path) -> None:
    """Image, heatmap and the trajectory with its waypoint order, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rgb = square_image(rgb)
    side = rgb.shape[0]
    figure, ax = plt.subplots(figsize=(5, 5.4))
    ax.imshow(rgb, extent=(0, side, side, 0))
    if prediction.heatmap is not None:
        # coloured where the map is high, transparent where it is low
        heat = np.clip(prediction.heatmap, 0, 1)
        rgba = plt.get_cmap("jet")(heat)
        rgba[..., 3] = 0.65 * heat / max(float(heat.max()), 1e-6)
        ax.imshow(rgba, extent=(0, side, side, 0))
    points = prediction.waypoints_px
    if np.isfinite(points).all():
        order = np.linspace(0, 1, len(points))
        ax.plot(points[:, 0], points[:, 1], "-", color="white", linewidth=2.5, alpha=0.8)
        ax.scatter(points[:, 0], points[:, 1], c=order, cmap="plasma", s=18, zorder=3, edgecolors="black",
                   linewidths=0.3)
        ax.annotate("start", points[0], color="white", fontsize=9, xytext=(4, -6), textcoords="offset points")
        ax.annotate("end", points[-1], color="white", fontsize=9, xytext=(4, -6), textcoords="offset points")
    ax.set_xlim(0, side)
    ax.set_ylim(side, 0)
    ax.axis("off")
    ax.set_title(f"{prediction.instruction!r} -> {prediction.primitive}", fontsize=10)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp.png")
    figure.savefig(temporary, dpi=110)
    plt.close(figure)
    temporary.replace(path)  # atomic: a failed run leaves no half-written picture


def read_image(path: Path) -> np.ndarray:
    import imageio.v2 as imageio

    if not path.is_file():
        raise UserError(f"--image {path} does not exist")
    try:
        return np.asarray(imageio.imread(path))
    except Exception as error:  # noqa: BLE001 - any decoder failure means "not an image"
        raise UserError(f"--image {path} is not an image file ({type(error).__name__}); pass a PNG or JPEG") from error


def read_scene_file(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise UserError(f"--scene {path} does not exist; pass a generated scene (DIR/scenes/scene_NNNNN.npz)")
    try:
        with np.load(path, allow_pickle=False) as scene:
            return {k: scene[k] for k in ("rgb", "depth", "K", "world_to_camera")}
    except (OSError, ValueError, KeyError, EOFError) as error:
        raise UserError(f"--scene {path} is not a generated ADL scene (.npz with rgb, depth, K, world_to_camera): "
                        f"{error}") from error


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m affordflow.predict", description=__doc__.split("\n\n")[0])
    parser.add_argument("--affordance", type=Path, default=None,
                        help="affordance checkpoint (AffordanceModule); not needed by an end-to-end policy")
    parser.add_argument("--policy", type=Path, required=True, help="ADL policy checkpoint (Policy)")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--image", type=Path, help="RGB image (PNG/JPEG); non-square images are centre-cropped")
    source.add_argument("--scene", type=Path, help="a generated ADL scene .npz (image, depth and camera)")
    parser.add_argument("--depth", type=Path, default=None, help="metric depth .npy of --image's size (RGB-D policies)")
    parser.add_argument("--instruction", required=True, help='what the user asks, e.g. "I am hungry"')
    parser.add_argument("--num_steps", type=int, default=None, help="sampler steps (default: the policy's own)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the policy's sampling noise (default: 0)")
    parser.add_argument("--out", type=Path, default=Path("overlay.png"), help="overlay picture (default: overlay.png)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    parser.add_argument("--device", default=None, help="cpu or cuda (default: cuda when available)")
    parser.add_argument("--precision", choices=PRECISIONS, default="fp32",
                        help="affordance model weights and activations (bf16: about 3x faster on CPUs with AMX; "
                             "see docs/performance.md); the policy follows its own inference_precision")
    return parser


def main(argv: list[str] | None = None) -> Prediction:
    args = build_parser().parse_args(argv)
    if args.out.exists() and not args.overwrite:
        raise UserError(f"--out {args.out} exists; pass --overwrite to replace it or choose another path")
    if args.out.suffix.lower() != ".png":
        raise UserError(f"--out {args.out} must be a .png file")
    camera = None
    if args.scene is not None:
        scene = read_scene_file(args.scene)
        rgb, depth, camera = scene["rgb"], scene["depth"], (scene["K"], scene["world_to_camera"])
    else:
        rgb = read_image(args.image)
        depth = None
        if args.depth is not None:
            if not args.depth.is_file():
                raise UserError(f"--depth {args.depth} does not exist")
            try:
                depth = np.load(args.depth, allow_pickle=False)
            except (OSError, ValueError) as error:
                raise UserError(f"--depth {args.depth} is not a .npy depth map: {error}") from error
            check_depth(depth, rgb)
    pipeline = Pipeline.from_checkpoints(args.affordance, args.policy, device=args.device, precision=args.precision)
    if pipeline.input.trajectory_space == "3d" and camera is None:
        raise UserError("this policy predicts 3D trajectories; pass --scene (which holds the camera) to see them "
                        "in the image")
    generator = torch.Generator().manual_seed(args.seed)
    prediction = pipeline.predict(rgb, args.instruction, depth=depth, num_steps=args.num_steps, generator=generator)
    if prediction.waypoints_m is not None:
        project_waypoints(prediction, *camera)
    draw_overlay(rgb, prediction, args.out)
    print(json.dumps({**prediction.as_json(), "overlay": str(args.out)}))
    return prediction


def entry(argv: list[str] | None = None) -> int:
    return run_cli(main, argv, prog="affordflow.predict")


if __name__ == "__main__":
    sys.exit(entry())
