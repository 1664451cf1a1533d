"""Which CPU kernel a 1-D convolution of the action U-Nets runs, measured on the machine
at hand: torch's direct convolution or im2col + one matrix multiply.

Neither wins on every CPU, and the shape alone does not say which will. Forward +
backward of the 4.6M Push-T U-Net's layers at batch 128 (benchmarks/conv_kernels.py,
docs/performance.md): on a 2-core AMD EPYC with AVX2 the matrix multiply was up to 2.6x
faster from 128 channels on; on a 2-core AMD EPYC with AVX-512 the direct kernel was
1.04-2.2x faster at every shape measured, so a rule written on the first machine slowed
training on the second to 0.68x. So, like `torch.backends.cudnn.benchmark`, a layer times
both kernels the first time it meets an input shape (on that very input, in the current
grad and autocast mode) and keeps the faster for every later call with the same key.

A measurement costs a few calls of the layer, once per shape: a fit with a fixed batch
size measures every layer at its first training step and its first validation step.
The choices are part of a run's state: `Policy` saves them in its checkpoints and a
resumed fit takes them over, so a resumed run computes with the same kernels (the two
round differently) and logs the same losses bit for bit.

`AFFORDFLOW_CONV1D` fixes the choice instead: `direct` or `matmul` for every layer
(reproducible across machines), `measure` (the default). Under deterministic algorithms
(`torch.use_deterministic_algorithms(True)`, which `Trainer(deterministic=True)` sets)
nothing is measured and every layer runs torch's direct kernel, so two runs of the same
seed compute the same, as Lightning turns `cudnn.benchmark` off there.
"""

from __future__ import annotations

import os
import time
from typing import Callable

import torch

ENV = "AFFORDFLOW_CONV1D"
SETTINGS = ("measure", "direct", "matmul")

#: calls per kernel in a measurement; the fastest counts (the first also warms up: oneDNN
#: builds its primitive then)
CALLS = 3

#: key -> True where the matrix multiply was faster
_choices: dict[tuple, bool] = {}


def setting() -> str:
    value = os.environ.get(ENV, "measure").strip().lower() or "measure"
    if value not in SETTINGS:
        raise ValueError(f"{ENV}={os.environ[ENV]!r} is not a Conv1d kernel setting; use one of {', '.join(SETTINGS)}")
    return value


def _key(conv: torch.nn.Conv1d, x: torch.Tensor, training: bool) -> tuple:
    autocast = str(torch.get_autocast_dtype("cpu")) if torch.is_autocast_enabled("cpu") else ""
    return (conv.in_channels, conv.out_channels, conv.kernel_size[0], conv.stride[0], conv.padding[0],
            conv.bias is not None, *x.shape, str(x.dtype), training, autocast, torch.get_num_threads())


def _seconds(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def _fastest(fn: Callable[[], object]) -> float:
    return min(_seconds(fn) for _ in range(CALLS))


def use_matmul(conv: torch.nn.Conv1d, x: torch.Tensor, direct: Callable, matmul: Callable) -> bool:
    """Whether `conv` should run `matmul(x, weight, bias)` rather than `direct(...)` on x.

    Measures both on first sight of the key (layer, input shape and dtype, grad and
    autocast mode, intra-op threads); in grad mode the timed call is forward + backward on
    detached copies, so the measurement leaves no trace in the caller's graph."""
    if torch.compiler.is_compiling():
        # under torch.compile the compiler picks its own kernels; checked first, so a trace
        # reads no environment and no choice table (either would break the graph at every layer)
        return False
    chosen = setting()
    if chosen != "measure":
        return chosen == "matmul"
    if torch.are_deterministic_algorithms_enabled():  # a measured choice may differ between runs
        return False
    training = torch.is_grad_enabled() and (x.requires_grad or conv.weight.requires_grad)
    key = _key(conv, x, training)
    if key in _choices:
        return _choices[key]
    weight, bias = conv.weight.detach(), None if conv.bias is None else conv.bias.detach()
    if training:
        inputs = [x.detach().requires_grad_(x.requires_grad), weight.requires_grad_(conv.weight.requires_grad)]
        if bias is not None:
            inputs.append(bias.requires_grad_(conv.bias.requires_grad))

        def run(kernel: Callable) -> Callable[[], None]:
            def call():
                y = kernel(*inputs[:2], inputs[2] if bias is not None else None)
                y.backward(torch.ones_like(y))
            return call
    else:
        def run(kernel: Callable) -> Callable[[], object]:
            return lambda: kernel(x, weight, bias)
    with torch.enable_grad() if training else torch.no_grad():
        direct_s, matmul_s = _fastest(run(direct)), _fastest(run(matmul))
    _choices[key] = matmul_s < direct_s
    return _choices[key]


def state() -> list[tuple]:
    """The choices made in this process, as plain tuples (a `weights_only` load reads them)."""
    return [(*key, choice) for key, choice in _choices.items()]


def load_state(items: list[tuple]) -> None:
    """Take over the choices of `state()` (a resumed run: the same kernels, the same rounding)."""
    for *key, choice in items:
        _choices[tuple(key)] = bool(choice)


def clear() -> None:
    _choices.clear()
