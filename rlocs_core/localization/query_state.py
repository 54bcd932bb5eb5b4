"""One query's state on its way through ``Localizer.localize``: what each stage reads and
what it leaves for the next (Modules II-IV, docs/architecture.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rlocs_core.execution.substeps import StageClock
from rlocs_core.interfaces import GlobalDescriptor
from rlocs_core.io.intrinsics import QueryIntrinsics
from rlocs_core.localization.candidates import describe_query
from rlocs_core.localization.coarse import CoarseOutcome
from rlocs_core.localization.escalation import Step
from rlocs_core.localization.prior import PriorUse
from rlocs_core.localization.query import Query
from rlocs_core.localization.records import Candidate, QueryResult


@dataclass(eq=False)
class QueryState:
    """A query between the stages of ``Localizer.localize``.

    ``conditioned``: extracted with the night parameters (escalation's first step).
    ``query``: its features, camera and keypoint labels, once extracted. ``descriptor``: its
    global descriptor, computed once where first needed (``global_descriptor``; the learned
    step is given the first attempt's). ``candidates`` and ``coarse``: Modules II-III's
    outcome; ``matched``: the query the coarse pose was found with, which Module IV refines
    (the first tier's has only its strongest keypoints). ``steps``: the escalation steps
    taken, in order; ``clock``: the seconds of each stage. ``prior``: what the query's
    position prior left to retrieval, where it has one.
    """

    name: str
    pixels: np.ndarray
    intrinsics: QueryIntrinsics
    image_path: Path | None = None
    descriptor: np.ndarray | None = None
    conditioned: bool = False
    query: Query | None = None
    candidates: list[Candidate] = field(default_factory=list)
    coarse: CoarseOutcome | None = None
    matched: Query | None = None
    steps: list[Step] = field(default_factory=list)
    clock: StageClock = field(default_factory=StageClock)
    prior: PriorUse | None = None

    def global_descriptor(self, descriptor: GlobalDescriptor) -> np.ndarray:
        """The query's global descriptor by ``descriptor``: the one held, else computed now
        (timed as ``retrieval``) and held."""
        if self.descriptor is None:
            with self.clock.stage("retrieval"):
                self.descriptor = describe_query(descriptor, self.query, self.pixels)
        return self.descriptor

    def result(self) -> QueryResult:
        """The record of Modules II-III's outcome, which Module IV completes."""
        coarse = self.coarse
        return QueryResult(self.name, None, coarse.failure, self.candidates, coarse.reranked,
                           coarse.winning_cluster, seconds=self.clock.seconds,
                           escalation=self.steps, intrinsics=self.intrinsics)
