"""The policy LightningModule: observation encoder + network + sampler.

    obs (B, To, ...) --normalize--> encoder --> global condition (B, C)
    sampler.loss(network, normalized action chunk (B, Tp, Da), condition)   training
    sampler.sample(network, (B, Tp, Da), condition) --unnormalize--> actions  inference

Closed loop (Diffusion Policy convention): the chunk covers Tp steps starting at the
first observed step; the Ta actions executed start at the last observed step, i.e.
`chunk[:, To - 1 : To - 1 + Ta]`. For open-loop trajectory prediction (ADL) To = 1 and
Ta = Tp, so the whole chunk is returned.

Every constructor argument is plain data, so `Policy.load_from_checkpoint(path)` rebuilds
the policy with no dataset: the normalizer and the EMA weights live in the checkpoint.
A checkpoint also holds the RNG states of torch, numpy and python, restored when `fit`
resumes from it, so a killed run continues as the uninterrupted run would have.
"""

from __future__ import annotations

import math
import random
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import nn

from affordflow.conventions import check_window, is_class_index, is_lowdim
from affordflow.nn import conv_kernel
from affordflow.nn.int8 import cpu_has_int8_kernels, has_int8_layers, int8_inference_copy
from affordflow.nn.lowp import InferenceCopy, cpu_has_bf16_kernels
from affordflow.registry import NETWORKS, OBS_ENCODERS, SAMPLERS

from .ema import EMA
from .normalizer import Normalizer

#: seed of the noise drawn during validation (see Policy.on_validation_epoch_start)
VALIDATION_SEED = 0
INFERENCE_PRECISIONS = ("auto", "fp32", "bf16", "int8")
#: samplers whose bf16 and int8 chunks stay within 2e-2 of fp32 (normalized units) on the
#: paper-size U-Net (docs/performance.md); the diffusion samplers amplify the network's
#: error past that, so "auto" keeps them in fp32
LOWP_AUTO_SAMPLERS = ("flow", "regression")
#: torch.compile modes for inference ("off": eager); "reduce-overhead" replays CUDA graphs on a GPU
INFERENCE_COMPILE_MODES = ("off", "default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")
CUDA_GRAPH_MODES = ("reduce-overhead", "max-autotune")


def check_inference_options(precision: str, compile: str) -> None:
    """Raise ValueError unless `precision` and `compile` are known values that go together
    (the compiled path runs the fp32 weights)."""
    if precision not in INFERENCE_PRECISIONS:
        raise ValueError(f"inference_precision must be one of {INFERENCE_PRECISIONS}, got {precision!r}")
    if compile not in INFERENCE_COMPILE_MODES:
        raise ValueError(f"inference_compile must be one of {INFERENCE_COMPILE_MODES}, got {compile!r}")
    if compile != "off" and precision not in ("auto", "fp32"):
        raise ValueError(
            f"inference_compile={compile!r} compiles the fp32 weights, so it does not go with "
            f"inference_precision={precision!r}; use inference_precision=fp32 (or auto), "
            "or inference_compile=off for the bf16 / int8 copies"
        )


class Policy(L.LightningModule):
    """Observation encoder + network + sampler, trained on windows of demonstrations.

    Args:
        shapes: per-step shape of every observation key, e.g. {keypoint: [18], agent_pos: [2]}
            (1-D low-dim, 3-D image, 0-D class index; see affordflow/conventions.py).
            Filled from the datamodule by `python -m affordflow.fit`; not written in configs.
        action_dim: action size Da (filled from the datamodule).
        n_obs_steps: observed steps To (filled from the datamodule).
        horizon: predicted chunk length Tp (filled from the datamodule).
        n_action_steps: executed actions Ta per chunk (filled from the datamodule).
        obs_encoder: observation encoder name in OBS_ENCODERS: lowdim | image.
        obs_encoder_kwargs: the encoder's own options (see its class, e.g. {crop_shape: [84, 84]}).
        network: noise/velocity network name in NETWORKS: unet1d | transformer.
        network_kwargs: the network's own options (e.g. {down_dims: [256, 512, 1024]}).
        sampler: generative method name in SAMPLERS: flow | ddpm | ddim | score | regression.
        sampler_kwargs: the sampler's own options (e.g. {num_inference_steps: 16}).
        lr: AdamW peak learning rate (after linear warm-up, cosine decay to zero).
        weight_decay: AdamW weight decay.
        betas: AdamW betas.
        warmup_steps: linear warm-up steps (at most half of the run).
        use_ema: keep an exponential moving average of the weights; validation, rollouts,
            `predict_action` and exported checkpoints then use it.
        ema_power: power of the EMA warm-up schedule, decay = 1 - (1 + step) ** -power.
        ema_max_decay: upper bound of the EMA decay.
        val_sample_batches: validation batches on which whole chunks are sampled and
            compared with the demonstrations (`val/action_mse`); 0 turns it off.
        inference_precision: weights `predict_chunk` / `predict_action` run with: fp32, bf16
            (a bf16 copy of the weights, refreshed whenever they change; see
            affordflow/nn/lowp.py and docs/performance.md for speed and error), int8 (an
            int8 copy of the layers with 1M+ weights, likewise; affordflow/nn/int8.py), or
            auto = for the flow and regression samplers on CPU, bf16 where the CPU has bf16
            matrix instructions (AMX or AVX-512 bf16), else int8 for a batch of 1 where the
            network has such layers and the CPU torch's x86 int8 kernels (where each was
            measured faster and within tolerance), fp32 elsewhere. Training and validation
            always run the fp32 weights.
        inference_compile: run `predict_chunk` / `predict_action` (rollouts, evaluate,
            predict) through `torch.compile` with this mode: off (eager) | default |
            reduce-overhead (on a GPU, each network call replays a CUDA graph) | max-autotune |
            max-autotune-no-cudagraphs. The observation encoder and the network are
            compiled on their first call (seconds to minutes), the sampler's loop and its
            noise stay eager, so a seeded chunk is the eager one up to kernel rounding.
            It compiles the fp32 weights: "auto" precision then means fp32, bf16 and int8
            are refused. See docs/performance.md.
    """

    #: constructor arguments taken from the datamodule (fit.py links them)
    DATA_LINKS = ("shapes", "action_dim", "n_obs_steps", "horizon", "n_action_steps")

    def __init__(
        self,
        shapes: dict[str, list[int]],
        action_dim: int,
        n_obs_steps: int = 2,
        horizon: int = 16,
        n_action_steps: int = 8,
        obs_encoder: str = "lowdim",
        obs_encoder_kwargs: dict[str, Any] | None = None,
        network: str = "unet1d",
        network_kwargs: dict[str, Any] | None = None,
        sampler: str = "flow",
        sampler_kwargs: dict[str, Any] | None = None,
        lr: float = 1e-4,
        weight_decay: float = 1e-6,
        betas: tuple[float, float] = (0.95, 0.999),
        warmup_steps: int = 500,
        use_ema: bool = True,
        ema_power: float = 0.75,
        ema_max_decay: float = 0.9999,
        val_sample_batches: int = 1,
        inference_precision: str = "auto",
        inference_compile: str = "off",
    ):
        super().__init__()
        self.save_hyperparameters()
        check_window(n_obs_steps, horizon, n_action_steps)
        if not shapes:
            raise ValueError("shapes must name at least one observation key, e.g. {agent_pos: [2]}")
        self.shapes = {key: tuple(int(d) for d in shape) for key, shape in shapes.items()}
        self.action_dim = int(action_dim)
        self.n_obs_steps, self.horizon, self.n_action_steps = n_obs_steps, horizon, n_action_steps

        lowdim = {key: shape for key, shape in self.shapes.items() if is_lowdim(shape)}
        self.normalizer = Normalizer({**lowdim, "action": (self.action_dim,)})
        encoder = OBS_ENCODERS.build(obs_encoder, obs_encoder_kwargs, shapes=self.shapes, n_obs_steps=n_obs_steps)
        net = NETWORKS.build(
            network, network_kwargs, input_dim=self.action_dim, global_cond_dim=encoder.output_dim, horizon=horizon
        )
        self.model = nn.ModuleDict({"obs_encoder": encoder, "network": net})
        self.sampler = SAMPLERS.build(sampler, sampler_kwargs)
        self.ema = EMA(self.model, power=ema_power, max_decay=ema_max_decay) if use_ema else None
        self.set_inference_options(inference_precision, inference_compile)
        # plain objects: never in the state_dict
        self._compiled_modules: dict[nn.Module, nn.Module] = {}  # module -> its torch.compile wrapper
        self._inference_copy = InferenceCopy()
        self._int8_copy = InferenceCopy(build=int8_inference_copy)
        self._int8_layers_of: tuple | None = None  # (model, whether it has layers the int8 copy converts)
        self._first_nonfinite: torch.Tensor | None = None  # see _check_finite

    @staticmethod
    def check_config(init_args: dict[str, Any]) -> None:
        """Fail on unknown plug-in names or options before anything is built (fit.py calls this)."""
        families = [
            (OBS_ENCODERS, "obs_encoder", "lowdim", ("shapes", "n_obs_steps")),
            (NETWORKS, "network", "unet1d", ("input_dim", "global_cond_dim", "horizon")),
            (SAMPLERS, "sampler", "flow", ()),
        ]
        for registry, key, default, filled in families:
            registry.check_options(init_args.get(key) or default, init_args.get(f"{key}_kwargs"), filled)

    # ------------------------------------------------------------------ data
    def setup(self, stage: str) -> None:
        # fit the normalizer on the training data once; a resumed or loaded checkpoint
        # brings its own statistics (restored after setup)
        if stage == "fit" and not bool(self.normalizer.fitted):
            datamodule = getattr(self.trainer, "datamodule", None)
            if datamodule is None or not hasattr(datamodule, "get_normalizer_data"):
                raise RuntimeError("Policy needs a datamodule with get_normalizer_data() to fit its normalizer")
            self.normalizer.fit(datamodule.get_normalizer_data())

    def _normalize_obs(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        missing = [key for key in self.shapes if key not in obs]
        if missing:
            raise KeyError(f"observation lacks key(s) {missing}; the policy expects {sorted(self.shapes)}")
        out = {}
        for key, shape in self.shapes.items():
            value = obs[key]
            if tuple(value.shape[2:]) != shape or value.shape[1] != self.n_obs_steps:
                raise ValueError(
                    f"observation {key!r} has shape {tuple(value.shape)}; expected (B, {self.n_obs_steps}, "
                    f"{', '.join(map(str, shape))})"
                )
            out[key] = self.normalizer.normalize(key, value) if is_lowdim(shape) else value
        return out

    def _eval_model(self) -> nn.ModuleDict:
        return self.ema.averaged if self.ema is not None else self.model

    def _inference_model(self, batch: int | None = None) -> nn.ModuleDict:
        """The eval model, or its bf16 / int8 copy where `inference_precision` asks for it
        (for "auto", int8 only for a batch of 1, where it was measured within tolerance:
        one activation scale per call serves a larger batch worse)."""
        model = self._eval_model()
        precision = self.inference_precision
        if self.inference_compile != "off":  # compiles the fp32 weights (see the class docstring)
            check_inference_options(precision, self.inference_compile)  # the attributes may be set directly
            return model
        if precision == "auto":
            precision = "fp32"
            if self.device.type == "cpu" and self.hparams.sampler in LOWP_AUTO_SAMPLERS:
                if cpu_has_bf16_kernels():
                    precision = "bf16"
                elif batch == 1 and cpu_has_int8_kernels() and self._has_int8_layers(model):
                    precision = "int8"
        if precision == "fp32":
            return model
        if self.device.type != "cpu":
            raise ValueError(f"inference_precision={self.inference_precision!r} is for CPU inference; this policy is on {self.device}")
        return (self._int8_copy if precision == "int8" else self._inference_copy).get(model)

    def set_inference_options(self, precision: str | None = None, compile: str | None = None) -> None:
        """Set `inference_precision` and / or `inference_compile` (None keeps the current
        one), checked as the constructor checks them: e.g. on a loaded checkpoint, as
        `affordflow.evaluate --inference_compile` does."""
        precision = self.inference_precision if precision is None else precision
        compile = self.inference_compile if compile is None else compile
        check_inference_options(precision, compile)  # before any change: a refused call changes nothing
        self.inference_precision, self.inference_compile = precision, compile

    def _compiled(self, module: nn.Module) -> nn.Module:
        """`module` under torch.compile with the `inference_compile` mode, wrapped once per
        module object (the EMA average is updated in place, so its wrapper stays valid)."""
        if module not in self._compiled_modules:
            mode = None if self.inference_compile == "default" else self.inference_compile
            self._compiled_modules[module] = torch.compile(module, mode=mode)
        return self._compiled_modules[module]

    def _has_int8_layers(self, model: nn.Module) -> bool:
        # the layer sizes are fixed for a model: walk it once, not per call
        if self._int8_layers_of is None or self._int8_layers_of[0] is not model:
            self._int8_layers_of = (model, has_int8_layers(model))
        return self._int8_layers_of[1]

    # -------------------------------------------------------------- training
    def compute_loss(self, batch: dict, model: nn.ModuleDict) -> torch.Tensor:
        cond = model["obs_encoder"](self._normalize_obs(batch["obs"]))
        target = self.normalizer.normalize("action", batch["action"])
        return self.sampler.loss(model["network"], target, cond)

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        loss = self.compute_loss(batch, self.model)
        self._check_finite(loss)
        self.log("train/loss", loss, prog_bar=True, batch_size=batch["action"].shape[0])
        return loss

    def _check_finite(self, loss: torch.Tensor) -> None:
        # Reading the loss on the host every step would stall a GPU pipeline. Instead the
        # first step with a non-finite loss is recorded on the device, and read only every
        # `log_every_n_steps` steps (when the logger reads the loss anyway) and at the end.
        step = torch.full((), self.global_step, dtype=torch.long, device=loss.device)
        if self._first_nonfinite is None or self._first_nonfinite.device != loss.device:
            self._first_nonfinite = torch.full((), -1, dtype=torch.long, device=loss.device)
        bad = ~torch.isfinite(loss.detach())
        self._first_nonfinite = torch.where(bad & (self._first_nonfinite < 0), step, self._first_nonfinite)
        interval = max(1, int(getattr(self._trainer, "log_every_n_steps", 1) or 1))
        if (self.global_step + 1) % interval == 0:
            self._raise_if_nonfinite()

    def _raise_if_nonfinite(self) -> None:
        if self._first_nonfinite is not None and (first := int(self._first_nonfinite)) >= 0:
            raise FloatingPointError(
                f"training loss became NaN/inf at step {first} (noticed at step {self.global_step}); check the data "
                "for NaN/inf and lower the learning rate"
            )

    def on_train_end(self) -> None:
        self._raise_if_nonfinite()

    def on_train_batch_end(self, outputs, batch, batch_idx) -> None:
        if self.ema is not None:
            # global_step counts the optimizer steps taken, so this is the n-th update
            self.ema.update(self.model, self.global_step)

    # ------------------------------------------------------------ checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        # tensors, ints and tuples only, so a `weights_only` torch.load (Lightning's default) reads them
        kind, keys, pos, has_gauss, gauss = np.random.get_state()
        checkpoint["rng_states"] = {
            "torch": torch.get_rng_state(), "python": random.getstate(),
            "numpy": (kind, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(gauss)),
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else [],
        }
        # the measured CPU convolution kernels: a resumed run computes with the same ones
        checkpoint["conv1d_kernels"] = conv_kernel.state()

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        # only a resumed fit takes the RNG states over; loading a checkpoint for inference
        # leaves the caller's random streams alone
        trainer = self._trainer
        states = checkpoint.get("rng_states")
        if states is None or trainer is None or trainer.state.fn != "fit":
            return
        torch.set_rng_state(states["torch"])
        kind, keys, pos, has_gauss, gauss = states["numpy"]
        np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))
        random.setstate(states["python"])
        if states["cuda"] and torch.cuda.is_available() and len(states["cuda"]) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(states["cuda"])
        conv_kernel.load_state(checkpoint.get("conv1d_kernels", []))

    def on_validation_epoch_start(self) -> None:
        # Validation draws its noise from a fixed seed and then hands the training RNG back
        # untouched: val/loss is comparable across epochs, and the training draws do not
        # depend on whether a validation ran (a run resumed right before one skips it).
        self._training_rng = (torch.get_rng_state(),
                              torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else [])
        torch.manual_seed(VALIDATION_SEED)

    def on_validation_epoch_end(self) -> None:
        cpu, cuda = self._training_rng
        torch.set_rng_state(cpu)
        if cuda:
            torch.cuda.set_rng_state_all(cuda)

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        batch_size = batch["action"].shape[0]
        model = self._eval_model()
        self.log("val/loss", self.compute_loss(batch, model), prog_bar=True, batch_size=batch_size)
        if batch_idx < self.hparams.val_sample_batches:
            predicted = self._sample(batch["obs"], model)
            error = (predicted - batch["action"]).square().mean()
            self.log("val/action_mse", error, batch_size=batch_size)

    def configure_optimizers(self):
        params = list(self.model.parameters())
        # The fused kernel updates every tensor in one pass, faster than the default foreach
        # AdamW (docs/performance.md, compute step); CPU and CUDA only, and not with fp16's
        # gradient scaler, which must unscale before clipping (see configure_gradient_clipping)
        fp16 = str(getattr(self._trainer, "precision", "")).startswith("16")
        fused = not fp16 and all(p.device.type in ("cpu", "cuda") and p.is_floating_point() for p in params)
        optimizer = torch.optim.AdamW(
            params, lr=self.hparams.lr, betas=tuple(self.hparams.betas),
            weight_decay=self.hparams.weight_decay, fused=fused,
        )
        total = max(1, int(self.trainer.estimated_stepping_batches))
        warmup = min(self.hparams.warmup_steps, total // 2)

        def lr_lambda(step: int) -> float:
            # linear warm-up, then cosine decay to zero
            if step < warmup:
                return (step + 1) / warmup
            progress = (step - warmup) / max(1, total - warmup)
            return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))

        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_lambda)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}

    def configure_gradient_clipping(self, optimizer, gradient_clip_val=None, gradient_clip_algorithm=None) -> None:
        # Lightning's mixed-precision plugin refuses to clip for a fused optimizer, because
        # fp16's gradient scaler would leave scaled gradients; bf16 has no scaler, so its
        # gradients are true-scale and are clipped here directly
        if gradient_clip_val and "bf16" in str(self.trainer.precision) and optimizer.defaults.get("fused"):
            if gradient_clip_algorithm not in (None, "norm"):
                raise ValueError(f"bf16 with a fused optimizer clips by norm only, got {gradient_clip_algorithm!r}")
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), gradient_clip_val)
            return
        self.clip_gradients(optimizer, gradient_clip_val, gradient_clip_algorithm)

    # ------------------------------------------------------------- inference
    def _sample(self, obs: dict, model: nn.ModuleDict, num_steps: int | None = None,
                generator: torch.Generator | None = None, compiled: bool = False) -> torch.Tensor:
        encoder, network = model["obs_encoder"], model["network"]
        if compiled:
            encoder, network = self._compiled(encoder), self._compiled(network)
            if self.device.type == "cuda" and self.inference_compile in CUDA_GRAPH_MODES:
                # a new chunk: outputs of the last one's graph replays may be overwritten
                # (every chunk returned is made by eager ops after the network, never a replay's buffer)
                torch.compiler.cudagraph_mark_step_begin()
        cond = encoder(self._normalize_obs(obs))
        shape = (cond.shape[0], self.horizon, self.action_dim)
        chunk = self.sampler.sample(network, shape, cond, num_steps=num_steps, generator=generator)
        return self.normalizer.unnormalize("action", chunk)

    @torch.no_grad()
    def predict_chunk(self, obs: dict, num_steps: int | None = None,
                      generator: torch.Generator | None = None) -> torch.Tensor:
        """The whole predicted chunk (B, Tp, Da) in raw action units."""
        if not bool(self.normalizer.fitted):
            raise RuntimeError("the policy's normalizer is not fitted: train it (fit) or load a trained checkpoint")
        obs = {key: self._as_tensor(key, value) for key, value in obs.items()}
        model = self._inference_model(batch=len(next(iter(obs.values()))) if obs else None)
        # only the model that runs needs eval mode (the EMA and bf16 copies always are in
        # it); switching the whole policy walks ~1000 modules twice, ~4 ms per call at paper size
        was_training = model.training
        if was_training:
            model.eval()
        try:
            return self._sample(obs, model, num_steps=num_steps, generator=generator,
                                compiled=self.inference_compile != "off")
        finally:
            if was_training:
                model.train()

    def _as_tensor(self, key: str, value) -> torch.Tensor:
        value = value if torch.is_tensor(value) else torch.from_numpy(np.asarray(value))
        dtype = torch.long if is_class_index(self.shapes.get(key, (0,))) else torch.float32
        return value.to(self.device, dtype)

    def predict_action(self, obs: dict, num_steps: int | None = None,
                       generator: torch.Generator | None = None) -> torch.Tensor:
        """Actions to execute (B, Ta, Da) in raw units, from obs of shape (B, To, ...)."""
        chunk = self.predict_chunk(obs, num_steps=num_steps, generator=generator)
        start = self.n_obs_steps - 1
        return chunk[:, start : start + self.n_action_steps]
