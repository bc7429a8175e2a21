"""The neural detector's networks and how their outputs are computed and read.

Both networks map ``(B, C, T)`` standardised features and a ``(B, 1, T)``
mask over padding to ``(B, 1 + K, T)`` outputs: row 0 the boundary logit
of every step, rows 1.. the logits of the ``K`` primitive labels.

``"tcn"``
    A temporal convolutional network: an input projection, ``depth``
    residual blocks of non-causal dilated convolutions (dilation ``2**i``,
    kernel ``kernel``; the receptive field grows as ``2**depth``), each
    after a layer norm over channels, and a 1x1 output head. Every layer's
    input is zero on padding, so a trajectory's output does not depend on
    the batch it is computed in.
``"bigru"``
    A bidirectional GRU (``depth // 3`` layers, ``width // 2`` units per
    direction) over packed sequences, between a linear input projection and
    a linear head.

torch is imported when a network is built or run, not with this module.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "ARCHS",
    "boundary_probabilities",
    "boundary_proba",
    "build_net",
    "collate",
    "label_log_proba",
    "network_outputs",
    "torch_and_device",
]

ARCHS = ("tcn", "bigru")


def build_net(
    arch: str, n_in: int, width: int, depth: int, kernel: int, n_classes: int, dropout: float
):
    """The network ``arch`` for ``n_in`` input channels: outputs ``(B, 1 + n_classes, T)``."""
    import torch
    from torch import nn

    class _ChannelNorm(nn.Module):
        """Layer norm over channels at every time step (no statistics over time).

        Computed as ``layer_norm`` over the last axis of the (B, T, C) view
        of the (B, C, T) input.
        """

        def __init__(self, c):
            super().__init__()
            self.weight = nn.Parameter(torch.ones(c))
            self.bias = nn.Parameter(torch.zeros(c))

        def forward(self, x):
            y = nn.functional.layer_norm(x.transpose(1, 2), (x.shape[1],), self.weight, self.bias)
            return y.transpose(1, 2)

    class TCN(nn.Module):
        """Non-causal dilated residual convolutions; padding keeps the length."""

        def __init__(self):
            super().__init__()
            self.inp = nn.Conv1d(n_in, width, 1)
            self.blocks = nn.ModuleList()
            for i in range(depth):
                dil = 2**i
                self.blocks.append(
                    nn.Sequential(
                        nn.Conv1d(
                            width, width, kernel, dilation=dil, padding=dil * (kernel - 1) // 2
                        ),
                        nn.GELU(),
                        nn.Dropout(dropout),
                        nn.Conv1d(width, width, 1),
                    )
                )
            self.norms = nn.ModuleList([_ChannelNorm(width) for _ in range(depth)])
            self.head = nn.Conv1d(width, 1 + n_classes, 1)

        def forward(self, x, mask):  # x: (B, C, T), mask: (B, 1, T)
            h = self.inp(x) * mask
            for blk, nrm in zip(self.blocks, self.norms, strict=True):
                # every layer's input is zero on padding, exactly like the
                # convolution's own zero padding of an unpadded sequence: the
                # output of a trajectory does not depend on its batch
                h = h + blk(nrm(h) * mask) * mask
            return self.head(h)  # (B, 1 + K, T)

    class BiGRU(nn.Module):
        """Bidirectional GRU over the packed (unpadded) sequences."""

        def __init__(self):
            super().__init__()
            self.inp = nn.Linear(n_in, width)
            self.rnn = nn.GRU(
                width,
                width // 2,
                num_layers=max(1, depth // 3),
                batch_first=True,
                bidirectional=True,
                dropout=dropout if depth // 3 > 1 else 0.0,
            )
            self.head = nn.Linear(width, 1 + n_classes)

        def forward(self, x, mask):
            lengths = mask[:, 0].sum(dim=1).long().cpu()
            h = self.inp(x.transpose(1, 2))
            packed = nn.utils.rnn.pack_padded_sequence(
                h, lengths, batch_first=True, enforce_sorted=False
            )
            out, _ = self.rnn(packed)
            out, _ = nn.utils.rnn.pad_packed_sequence(
                out, batch_first=True, total_length=x.shape[2]
            )
            return self.head(out).transpose(1, 2)

    if arch == "tcn":
        return TCN()
    if arch == "bigru":
        return BiGRU()
    raise ValueError(f"arch must be one of {ARCHS}; got {arch!r}")


def torch_and_device(threads: int | None, device: str):
    """torch with ``threads`` set (None: left as it is), and the device ``device`` names.

    ``"auto"`` takes a GPU when one is present.
    """
    import torch

    if threads is not None:
        torch.set_num_threads(int(threads))
    if device == "auto":
        dev = "cuda" if torch.cuda.is_available() else "cpu"
    else:
        dev = device
    return torch, torch.device(dev)


def collate(bi, feats, targets, classes, torch, device):
    """Zero-padded batch of trajectories ``bi``: features, mask, targets, classes."""
    t = max(len(feats[i]) for i in bi)
    b = len(bi)
    x = np.zeros((b, feats[bi[0]].shape[1], t), dtype=np.float32)
    m = np.zeros((b, 1, t), dtype=np.float32)
    y = np.zeros((b, t), dtype=np.float32)
    c = np.zeros((b, t), dtype=np.int64)
    for j, i in enumerate(bi):
        n = len(feats[i])
        x[j, :, :n] = feats[i].T
        m[j, 0, :n] = 1.0
        if targets is not None:
            y[j, :n] = targets[i]
        if classes:
            c[j, :n] = classes[i]
    return (
        torch.from_numpy(x).to(device),
        torch.from_numpy(m).to(device),
        torch.from_numpy(y).to(device),
        torch.from_numpy(c).to(device),
    )


def network_outputs(net, feats, torch, device, batch: int = 32):
    """Outputs ``(1 + K, T_i)`` of ``net`` for every feature array, in batches by length.

    The trajectories are sorted by length and run ``batch`` at a time, so
    little padding is computed.
    """
    outs: list = [None] * len(feats)
    order = np.argsort([len(f) for f in feats], kind="stable")
    with torch.inference_mode():
        for s in range(0, len(order), batch):
            bi = order[s : s + batch]
            x, m, _, _ = collate(bi, feats, None, [], torch, device)
            o = net(x, m).float().cpu().numpy()
            for j, i in enumerate(bi):
                outs[i] = o[j, :, : len(feats[i])]
    return outs


def boundary_proba(o: np.ndarray) -> np.ndarray:
    """Boundary probability per step from network outputs (row 0: the logit)."""
    return 1.0 / (1.0 + np.exp(-o[0]))


def boundary_probabilities(net, feats, torch, device) -> list[np.ndarray]:
    """Boundary probability per step of ``net`` on every feature array."""
    return [boundary_proba(o) for o in network_outputs(net, feats, torch, device)]


def label_log_proba(logits: np.ndarray) -> np.ndarray:
    """Log-softmax of label logits ``(K, T)`` over the labels, in their dtype."""
    top = logits.max(axis=0, keepdims=True)
    return logits - top - np.log(np.exp(logits - top).sum(axis=0, keepdims=True))
