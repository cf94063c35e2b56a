"""Training the verifier network (PyTorch, the optional ``[train]`` extra; never imported by the
daemon).

The network (``NETWORK``, ~17 k parameters): three 3×3 convolutions (8, 16, 32 channels, each
ReLU + 2×2 max-pool) on the 4 × 24 × 24 input, a 32-unit hidden layer and 4 outputs (logit, du,
dv, dlog r; ``verifier`` module doc).  Loss: binary cross-entropy on the logit (positives weighted
up to balance the classes, capped at ``MAX_POS_WEIGHT``; windows labelled
``samples.REGRESSION_ONLY`` left out) plus smooth-L1 on the corrections of every window on a
ball.  Adam, ``epochs`` passes, batch ``BATCH``; seeded (torch, numpy), deterministic
on the CPU with ``threads`` threads.  The trained network is exported to ONNX (opset 13, dynamic
batch) for ``cv2.dnn``.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from typing import Any

import numpy as np

from qbotd.perception.learning.samples import Samples

BATCH = 64
MAX_POS_WEIGHT = 4.0
LEARNING_RATE = 3e-3
REGRESSION_WEIGHT = 2.0


def _torch() -> Any:
    # On a shared machine OpenMP's spinning workers steal the CPU they wait for.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    try:
        import torch
    except ImportError:
        raise RuntimeError(
            "training needs PyTorch: pip install 'qbotd[train]' (CPU build: pip install torch==2.13.0)"
        ) from None
    return torch


def network(patch_px: int) -> Any:
    torch = _torch()
    nn = torch.nn
    side = patch_px // 8
    return nn.Sequential(
        nn.Conv2d(4, 8, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
        nn.Conv2d(8, 16, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
        nn.Conv2d(16, 32, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
        nn.Flatten(), nn.Linear(32 * side * side, 32), nn.ReLU(), nn.Linear(32, 4),
    )


def train(
    samples: Samples,
    *,
    patch_px: int,
    epochs: int,
    seed: int,
    threads: int = 2,
    progress: Callable[[int, int, float], None] | None = None,
) -> bytes:
    """Train on ``samples``; the network as ONNX bytes.  ``progress(epoch, epochs, loss)``."""
    torch = _torch()
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    rng = np.random.default_rng(seed)
    net = network(patch_px)
    opt = torch.optim.Adam(net.parameters(), lr=LEARNING_RATE)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs))
    x = torch.from_numpy(samples.x)
    y = torch.from_numpy(samples.y)
    t = torch.from_numpy(samples.target)
    pos = float((samples.y > 0.5).sum())
    neg = float((samples.y == 0).sum())
    pos_weight = torch.tensor(min(MAX_POS_WEIGHT, neg / max(pos, 1.0)))
    bce = torch.nn.BCEWithLogitsLoss(pos_weight=pos_weight, reduction="none")
    n = samples.y.size
    for epoch in range(epochs):
        net.train()
        order = torch.from_numpy(rng.permutation(n))
        total = 0.0
        for start in range(0, n, BATCH):
            idx = order[start : start + BATCH]
            xb, yb, tb = x[idx], y[idx], t[idx]
            if rng.random() < 0.5:  # a mirrored ball is a ball; du flips sign
                xb = torch.flip(xb, dims=[3])
                tb = tb * torch.tensor([-1.0, 1.0, 1.0])
            out = net(xb)
            labelled = yb >= 0
            loss = (bce(out[:, 0], yb.clamp(min=0.0)) * labelled).sum() / labelled.sum().clamp(min=1)
            mask = yb != 0
            if bool(mask.any()):
                loss = loss + REGRESSION_WEIGHT * torch.nn.functional.smooth_l1_loss(out[mask, 1:4], tb[mask], beta=0.2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.item()) * int(idx.numel())
        sched.step()
        if progress is not None:
            progress(epoch + 1, epochs, total / max(n, 1))
    net.eval()
    buf = io.BytesIO()
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            net, torch.zeros(1, 4, patch_px, patch_px), buf, input_names=["patches"], output_names=["scores"],
            dynamic_axes={"patches": {0: "n"}, "scores": {0: "n"}}, opset_version=13, dynamo=False,
        )
    return buf.getvalue()
