"""Training of the neural detector's network, with checkpoints, and the decision on validation data.

The target of every step is the boundary indicator smoothed with a Gaussian
of ``target_sigma`` steps (:func:`smoothed_targets`), boundaries being rare
events; the loss is a binary cross-entropy whose positive part is weighted
by ``pos_weight``, plus ``label_weight`` times the cross-entropy of the
primitive labels when the network has a label head. Training runs AdamW
with a one-cycle (cosine) learning-rate schedule and gradient clipping over
batches of trajectories of similar length (padded and masked), computes
the validation F-score after every epoch, keeps the epoch with the best one
and stops early after ``patience`` epochs without a better one. Epoch seeds
make a run repeatable, and a per-epoch checkpoint lets an interrupted run
resume to the same model.

The decision (threshold and minimum distance of the peak picking) is the
best of a small grid by the F-score at the margin (:func:`tune_decision`).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from ...metrics import f_score
from ..base import peaks_to_boundaries
from .networks import boundary_probabilities, collate

__all__ = ["TrainingMixin", "smoothed_targets", "tune_decision", "validation_f"]


def smoothed_targets(n: int, bounds: np.ndarray, sigma: float) -> np.ndarray:
    """Boundary target of ``n`` steps: ``exp(-d**2 / (2 sigma**2))``, ``d`` the distance to
    the nearest boundary (with ``sigma = 0``: 1 at the boundaries, 0 elsewhere)."""
    y = np.zeros(n, dtype=np.float32)
    if len(bounds) == 0:
        return y
    idx = np.arange(n)
    # distance to the nearest boundary
    pos = np.searchsorted(bounds, idx)
    left = np.abs(idx - bounds[np.clip(pos - 1, 0, len(bounds) - 1)])
    right = np.abs(bounds[np.clip(pos, 0, len(bounds) - 1)] - idx)
    d = np.minimum(left, right).astype(np.float32)
    return np.exp(-0.5 * (d / sigma) ** 2) if sigma > 0 else (d == 0).astype(np.float32)


def validation_f(net, feats, bounds, margin, torch, device) -> float:
    """F-score at ``margin`` of ``net``'s peaks above 0.5 at least ``margin`` apart."""
    net.eval()
    probs = boundary_probabilities(net, feats, torch, device)
    pred = [peaks_to_boundaries(p, 0.5, max(1, margin)) for p in probs]
    return float(f_score(bounds, pred, margin=margin).f)


#: thresholds of :func:`tune_decision`; ``segment_scale`` adds the low ones
THRESHOLDS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
LOW_THRESHOLDS = (0.05, 0.1, 0.15)
#: minimum distances as shares of the median labelled segment (``segment_scale``)
SEGMENT_SHARES = (0.25, 0.5, 0.75)


def tune_decision(probs, bounds, margin, segment_scale: bool = False):
    """Threshold, minimum distance and F of the best decision on a grid (F at ``margin``).

    The grid: minimum distances of 1/2, 1, 2 and 3 margins, thresholds
    :data:`THRESHOLDS`. ``segment_scale=True`` (labelled recordings whose
    segments may be far longer than the margin) adds minimum distances of
    :data:`SEGMENT_SHARES` of the median labelled segment and the thresholds
    :data:`LOW_THRESHOLDS`.
    """
    best = (-1.0, 0.5, margin)
    distances = {max(1, margin // 2), margin, 2 * margin, 3 * margin}
    thresholds = THRESHOLDS
    if segment_scale:
        edges = [np.concatenate([[0], b, [len(p)]]) for p, b in zip(probs, bounds, strict=True)]
        lengths = [np.diff(e) for e in edges]
        median = float(np.median(np.concatenate(lengths))) if lengths else 0.0
        distances |= {max(1, int(round(q * median))) for q in SEGMENT_SHARES}
        thresholds = LOW_THRESHOLDS + THRESHOLDS
    for md in sorted(distances):
        for th in thresholds:
            pred = [peaks_to_boundaries(p, th, md) for p in probs]
            f = float(f_score(bounds, pred, margin=margin).f)
            if f > best[0] + 1e-12:
                best = (f, th, md)
    return float(best[1]), int(best[2]), float(best[0])


class TrainingMixin:
    """The training loop and its checkpoints, for :class:`NeuralSegmenter`.

    Reads the segmenter's settings (``batch_size``, ``weight_decay``,
    ``pos_weight``, ``label_weight``, ``patience``, ``seed``, ``progress``,
    ``target_sigma``) and its learned ``classes_``.
    """

    def _training_targets(self, feats, Bm, labels):
        """Smoothed boundary targets and per-step classes (-100: no class)."""
        cls_index = {c: i for i, c in enumerate(self.classes_)}
        targets, classes = [], []
        for i, (f, b) in enumerate(zip(feats, Bm, strict=True)):
            targets.append(smoothed_targets(len(f), b, self.target_sigma))
            if self.classes_:
                edges = np.concatenate([[0], b, [len(f)]])
                if labels is None or len(labels[i]) != len(edges) - 1:
                    c = np.full(len(f), -100)
                else:
                    c = np.repeat([cls_index.get(s, -100) for s in labels[i]], np.diff(edges))
                classes.append(c.astype(np.int64))
        return targets, classes

    def _train_loop(
        self,
        net,
        feats,
        targets,
        classes,
        val_feats,
        val_bounds,
        epochs,
        lr,
        ckpt,
        desc,
        torch,
        device,
    ) -> dict:
        """Train ``net`` in place; keeps the epoch with the best validation F."""
        k = len(self.classes_)
        opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=self.weight_decay)
        n_batches = math.ceil(len(feats) / self.batch_size)
        sched = torch.optim.lr_scheduler.OneCycleLR(
            opt, max_lr=lr, total_steps=max(1, epochs * n_batches), pct_start=0.15
        )
        margin = self._margin()
        state = {"epoch": 0, "best_f": -1.0, "bad": 0, "best": None, "history": []}
        fingerprint = self._fingerprint(feats, [np.flatnonzero(t > 0.99) for t in targets])
        if ckpt is not None and ckpt.exists():
            state = self._load_checkpoint(ckpt, fingerprint, net, opt, sched, state)
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=epochs, initial=state["epoch"], desc=desc, unit="epoch")
        lengths = np.array([len(f) for f in feats])
        all_idx = np.arange(len(feats))
        pos_w = torch.tensor(float(self.pos_weight), device=device)
        for epoch in range(state["epoch"], epochs):
            net.train()
            erng = np.random.default_rng([self.seed, epoch])
            total, count = 0.0, 0
            for bi in self._length_buckets(all_idx, lengths, erng):
                xb, mb, yb, cb = collate(bi, feats, targets, classes, torch, device)
                out = net(xb, mb)
                m = mb[:, 0]
                bce = torch.nn.functional.binary_cross_entropy_with_logits(
                    out[:, 0], yb, reduction="none", pos_weight=pos_w
                )
                loss = (bce * m).sum() / m.sum()
                if k:
                    cb = torch.where(m > 0, cb, torch.full_like(cb, -100))
                    ce = torch.nn.functional.cross_entropy(
                        out[:, 1:], cb, reduction="none", ignore_index=-100
                    )
                    n_lab = (cb != -100).sum()
                    if int(n_lab) > 0:
                        loss = loss + self.label_weight * ce.sum() / n_lab
                opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
                opt.step()
                sched.step()
                total += float(loss.detach()) * len(bi)
                count += len(bi)
            val_f = validation_f(net, val_feats, val_bounds, margin, torch, device)
            state["history"].append(
                {"epoch": epoch, "loss": total / max(count, 1), "val_f": val_f, "stage": desc}
            )
            if val_f > state["best_f"]:
                state["best_f"], state["bad"] = val_f, 0
                state["best"] = {k_: v.detach().cpu().clone() for k_, v in net.state_dict().items()}
            else:
                state["bad"] += 1
            state["epoch"] = epoch + 1
            if bar is not None:
                bar.set_postfix(loss=f"{total / max(count, 1):.4f}", val_f=f"{val_f:.3f}")
                bar.update(1)
            if ckpt is not None:
                self._save_checkpoint(ckpt, fingerprint, net, opt, sched, state)
            if state["bad"] >= self.patience:
                break
        if bar is not None:
            bar.close()
        if state["best"] is not None:
            net.load_state_dict(state["best"])
        net.eval()
        return state

    def _fingerprint(self, feats, bounds) -> str:
        """Hash of the settings and the data that a checkpoint must match to be resumed."""
        h = hashlib.sha256()
        h.update(
            json.dumps(
                # settings that do not change what is learned are left out
                self.get_params()
                | {"checkpoint": None, "progress": None, "threads": None, "device": None},
                sort_keys=True,
                default=str,
            ).encode()
        )
        h.update(str(len(feats)).encode())
        for f, b in zip(feats[:50], bounds[:50], strict=False):
            h.update(np.ascontiguousarray(f[:20]).tobytes())
            h.update(np.asarray(b).tobytes())
        return h.hexdigest()[:16]

    def _save_checkpoint(self, path: Path, fingerprint, net, opt, sched, state) -> None:
        """Write the training state after an epoch (tensors only, atomically)."""
        import torch

        from ..._io import atomic_writer

        payload = {
            "fingerprint": fingerprint,
            "epoch": state["epoch"],
            "best_f": state["best_f"],
            "bad": state["bad"],
            "history": json.dumps(state["history"]),
            "net": net.state_dict(),
            "best": state["best"],
            "opt": opt.state_dict(),
            "sched": sched.state_dict(),
        }
        with atomic_writer(path) as fh:
            torch.save(payload, fh)

    def _load_checkpoint(self, path: Path, fingerprint, net, opt, sched, state) -> dict:
        """Restore ``net``, ``opt`` and ``sched`` from a checkpoint of the same fingerprint."""
        import torch

        try:
            payload = torch.load(path, weights_only=True, map_location="cpu")
        except Exception as exc:  # noqa: BLE001 - any unreadable checkpoint
            raise ValueError(f"{path}: not a readable probseg checkpoint ({exc})") from None
        if not isinstance(payload, dict) or payload.get("fingerprint") != fingerprint:
            raise ValueError(
                f"{path}: checkpoint belongs to other settings or data; delete it or "
                "choose another checkpoint path"
            )
        net.load_state_dict(payload["net"])
        opt.load_state_dict(payload["opt"])
        sched.load_state_dict(payload["sched"])
        return {
            "epoch": int(payload["epoch"]),
            "best_f": float(payload["best_f"]),
            "bad": int(payload["bad"]),
            "best": payload["best"],
            "history": json.loads(payload["history"]),
        }

    def _length_buckets(self, idx: np.ndarray, lengths: np.ndarray, rng) -> list[np.ndarray]:
        """Batches of ``idx`` in random order, sorted by length inside random pools.

        Trajectories of similar length share a batch, so padding stays small.
        """
        idx = rng.permutation(idx)
        pool = self.batch_size * 20
        out = []
        for s in range(0, len(idx), pool):
            chunk = idx[s : s + pool]
            chunk = chunk[np.argsort(lengths[chunk], kind="stable")]
            out.extend(
                chunk[j : j + self.batch_size] for j in range(0, len(chunk), self.batch_size)
            )
        order = rng.permutation(len(out))
        return [out[i] for i in order]
