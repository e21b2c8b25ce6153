"""Per-keyframe affine colour correction (exposure / white balance) learned with the map.

Auto-exposure cameras (7-Scenes, TUM) record the same surface with a different gain and offset
from frame to frame. The map keeps one canonical colour; keyframe k sees it through a per-channel
affine map ``c_k = exp(a_k) * c + b_k`` (``a_k``, ``b_k``: (3,) per RGB channel, colour in [0, 1]).
The parameters of all keyframes of a sub-map are one (N_kf, 6) table ``[a | b]``, trained by the
same optimiser as the map (its own learning rate).

Gauge (``TrainConfig.exposure_gauge``): any common per-channel gain G and offset B could move
between the map's colour and the corrections (``c -> G c + B`` with ``exp(a_k) -> exp(a_k) / G``,
``b_k -> b_k - exp(a_k) B / G``), so two constraints per channel fix which exposure the canonical
colour has:

- ``first``: the first keyframe added (the sub-map's anchor) is pinned to the identity; the
  canonical colour is the anchor's exposure.
- ``mean``: the corrections of the sub-map's keyframes have zero mean per channel,
  ``mean_k a_k = 0`` (geometric-mean gain 1) and ``mean_k b_k = 0``; the canonical colour is the
  keyframes' average exposure. Implemented by re-centring in the forward pass: the table used is
  ``w - mean_k(w)`` over the keyframes still in the sub-map, so the constraint holds exactly at every
  step, the gradient reaching ``w`` is the constrained one (projected onto zero mean) and no extra
  loss weight is needed. The alternatives were rejected: a penalty ``|mean w|^2`` holds the gauge only
  approximately and adds a weight to tune; projecting ``w`` after each optimiser step would have to
  hook into the shared Adam (and Adam's per-element scaling moves the mean between projections).
  The raw mean itself is free (it gets no gradient from the loss but Adam may drift it); it is
  invisible. A new keyframe's raw row starts at the current raw mean, i.e. at a zero correction,
  so adding it changes no other keyframe's correction; a removed keyframe leaves the mean.

Evaluation renders the map's canonical colour by default, i.e. **no per-view correction** (an evaluation
view is not a keyframe, so it has no learned correction); the gain of the correction shows in the
training loss and in how close the canonical colour is to each view. ``EvalConfig.exposure: keyframes``
renders each view through :meth:`KeyframeExposure.at_frame` instead: the correction of the sub-map's
keyframes nearest in time, interpolated to the view's frame (auto-exposure changes smoothly over a few
frames). It uses nothing of the view itself.
"""
from __future__ import annotations

from typing import Literal

import numpy as np
import torch
from torch import nn

from ngel.octree.features import ParamOptimizer, grow_param_in_optimizer

GAUGES = ("first", "mean")


class KeyframeExposure(nn.Module):
    """Table of per-keyframe affine colour corrections (see module docstring); ``gauge`` first | mean."""

    def __init__(self, device: torch.device | str = "cpu", gauge: Literal["first", "mean"] = "first") -> None:
        super().__init__()
        if gauge not in GAUGES:
            raise ValueError(f"exposure gauge must be one of {'|'.join(GAUGES)}, got {gauge!r}")
        self.device = torch.device(device)
        self.gauge = gauge
        self.weight = nn.Parameter(torch.zeros(0, 6, device=self.device))
        self.rows: dict[int, int] = {}  # keyframe id -> row of ``weight`` (keyframes in the sub-map)

    def add(self, kf_id: int, opt: ParamOptimizer | None = None) -> None:
        """Give keyframe ``kf_id`` a row (identity correction); ``opt`` holding ``weight`` is padded."""
        if kf_id in self.rows:
            return
        old = self.weight
        row = torch.zeros(1, 6, device=self.device)
        if self.gauge == "mean" and self.rows:
            row = old.detach()[self._active_rows()].mean(0, keepdim=True)  # zero correction after re-centring
        new = nn.Parameter(torch.cat([old.detach(), row], dim=0))
        grow_param_in_optimizer(opt, old, new)
        self.weight = new
        self.rows[kf_id] = new.shape[0] - 1

    def remove(self, kf_id: int) -> None:
        """Drop keyframe ``kf_id`` (its row stays in ``weight``, unused, outside the mean)."""
        self.rows.pop(kf_id, None)

    def _active_rows(self) -> torch.Tensor:
        """Rows of the keyframes still in the sub-map, ascending (what the mean gauge averages)."""
        return torch.tensor(sorted(self.rows.values()), dtype=torch.long, device=self.device)

    def _table(self) -> torch.Tensor:
        """(N_rows, 6) parameters in the gauge: the first row pinned to zero (identity, no gradient),
        or every row minus the mean of the sub-map's keyframes' rows."""
        w = self.weight
        if w.shape[0] == 0:
            return w
        if self.gauge == "mean":
            if not self.rows:
                return w
            return w - w[self._active_rows()].mean(0, keepdim=True)
        return torch.cat([w[:1].detach() * 0.0, w[1:]], dim=0)

    def row_index(self, kf_ids: torch.Tensor) -> torch.Tensor:
        """Keyframe ids (M,) int64 -> rows (M,) int64 (every id must have been added)."""
        ids = sorted(self.rows)
        keys = torch.tensor(ids, dtype=torch.long, device=kf_ids.device)
        vals = torch.tensor([self.rows[i] for i in ids], dtype=torch.long, device=kf_ids.device)
        pos = torch.searchsorted(keys, kf_ids)
        if bool((pos >= len(ids)).any()) or bool((keys[pos.clamp(max=len(ids) - 1)] != kf_ids).any()):
            raise KeyError("a ray's keyframe has no exposure row")
        return vals[pos]

    def correct(self, rgb: torch.Tensor, kf_ids: torch.Tensor) -> torch.Tensor:
        """Canonical colour ``rgb`` (M, 3) of rays seen by keyframes ``kf_ids`` (M,) -> the colour
        each keyframe would record, ``exp(a_k) * rgb + b_k`` (differentiable in both)."""
        p = self._table().index_select(0, self.row_index(kf_ids))
        return torch.exp(p[:, :3]) * rgb + p[:, 3:]

    def gain_bias(self, kf_id: int) -> tuple[np.ndarray, np.ndarray]:
        """(gain (3,), bias (3,)) of one keyframe: its recorded colour = gain * canonical + bias."""
        p = self._table()[self.rows[kf_id]].detach().cpu().numpy().astype(np.float64)
        return np.exp(p[:3]), p[3:]

    def at_frame(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """(gain (3,), bias (3,)) for a view at replay frame index ``frame``: the gauge's log-gains and
        biases of the sub-map's keyframes (ids are replay frame indices) interpolated linearly between the
        keyframes before and after ``frame``, the nearest keyframe's outside their span; identity when the
        sub-map has no keyframe. At a keyframe it is that keyframe's correction (:meth:`gain_bias`)."""
        if not self.rows:
            return np.ones(3), np.zeros(3)
        ids = sorted(self.rows)
        tab = self._table().detach().cpu().numpy().astype(np.float64)[[self.rows[i] for i in ids]]
        p = np.array([np.interp(float(frame), ids, tab[:, c]) for c in range(6)])
        return np.exp(p[:3]), p[3:]

    def memory_bytes(self) -> int:
        return int(self.weight.numel() * self.weight.element_size())
