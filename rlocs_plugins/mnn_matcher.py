"""Mutual-nearest-neighbour matching with Lowe's ratio test, on torch (multi-threaded BLAS)."""

from __future__ import annotations

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from rlocs_core.features import Features, Matches
from rlocs_core.interfaces import Matcher


class MnnParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    ratio_threshold: float = Field(
        0.8, gt=0.0, le=1.0, description="max d1/d2 (Lowe); 1.0 disables the test"
    )
    mutual: bool = Field(True, description="keep only pairs that are each other's nearest")
    max_distance: float | None = Field(None, gt=0.0, description="max descriptor L2 distance")


class MutualNearestNeighbourMatcher(Matcher):
    """Brute-force L2 matching: nearest neighbours, ratio test, mutual check."""

    name = "mnn"
    Params = MnnParams

    def match(self, a: Features, b: Features) -> Matches:
        if len(a) == 0 or len(b) == 0:
            return Matches.empty()
        if a.dimension != b.dimension:
            raise ValueError(f"descriptor sizes differ: {a.dimension} vs {b.dimension}")
        da = torch.from_numpy(np.ascontiguousarray(a.descriptors, dtype=np.float32))
        db = torch.from_numpy(np.ascontiguousarray(b.descriptors, dtype=np.float32))
        norm_a, norm_b = (da * da).sum(1), (db * db).sum(1)
        # |a-b|² = |a|² + |b|² - 2ab. Per row |a|² is constant, so rank by 2ab - |b|²: one
        # matrix product and no full-size temporaries.
        score_rows = torch.addmm(-norm_b[None], da, db.T, alpha=2.0)
        k = min(2, len(b))
        best, nearest = score_rows.topk(k, dim=1)
        del score_rows
        d1 = (norm_a - best[:, 0]).clamp(min=0.0).sqrt()
        keep = torch.ones(len(a), dtype=torch.bool)
        score = torch.ones(len(a))
        if k == 2:
            d2 = (norm_a - best[:, 1]).clamp(min=0.0).sqrt()
            ratio = d1 / d2.clamp(min=1e-12)
            score = 1.0 - ratio
            if self.params.ratio_threshold < 1.0:
                keep &= ratio < self.params.ratio_threshold
        if self.params.max_distance is not None:
            keep &= d1 <= self.params.max_distance
        rows = torch.nonzero(keep).squeeze(1)
        columns = nearest[rows, 0]
        if self.params.mutual and len(rows):
            # The reverse search only for the columns that were chosen: far fewer than all,
            # and a row-wise argmax, which is several times faster than a column-wise one.
            unique_columns, position = torch.unique(columns, return_inverse=True)
            score_columns = torch.addmm(-norm_a[None], db[unique_columns], da.T, alpha=2.0)
            mutual = score_columns.argmax(dim=1)[position] == rows
            rows, columns = rows[mutual], columns[mutual]
        indices = torch.stack([rows, columns], dim=1).numpy().astype(np.int64)
        return Matches(indices, score[rows].numpy().astype(np.float32))
