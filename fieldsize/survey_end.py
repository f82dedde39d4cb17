"""The end of a survey, a stage of its own: the final fruit table is made once, and every sink is told
how the survey ended, whatever ended it.

Each sink finishes even when another fails before it (a full disk under the CSV must not cost the
recording its footer); the sinks after a failed one are told the survey failed (so the manifest, the last
sink, never calls complete a run whose outputs are not), and the first failure is raised once all have
finished.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from fieldsize.errors import SinkError

if TYPE_CHECKING:
    from fieldsize.fruit_stage import FruitStage
    from fieldsize.fruit_table import FruitTable
    from fieldsize.pipeline import SurveyStats
    from fieldsize.protocols import Sink


@dataclass(frozen=True)
class SurveyEnd:
    status: str  # complete, interrupted, or "failed: <message>"
    stats: dict[str, Any]  # SurveyStats.to_dict() with the fruit counts
    fruits: FruitTable | None = None  # the final table, when the survey tracks fruit

    @property
    def complete(self) -> bool:
        return self.status == "complete"


def end_survey(sinks: Sequence[Sink], stats: SurveyStats, status: str, fruit_stage: FruitStage | None = None) -> SurveyEnd:
    """Make the final fruit table, record its counts in `stats`, and finish every sink with it."""
    fruits = None
    if fruit_stage is not None and stats.frames:
        fruits = fruit_stage.finish()
        stats.fruits, stats.fruits_sized = len(fruits), fruits.sized
        stats.tracks_not_fruit = fruits.not_fruit
        stats.tracks_unverified = fruits.unverified
        stats.fruit_tables, stats.camera_paths = fruit_stage.tables, fruit_stage.path_solves
        stats.fruit_table_ms = fruit_stage.table_ms
    end = SurveyEnd(" ".join(status.split()), stats.to_dict(), fruits)
    failure: SinkError | None = None
    told = end
    for sink in sinks:
        try:
            sink.finish(told)
        except SinkError as exc:
            if failure is None:
                failure = exc
                told = replace(end, status=f"failed: {exc}") if end.complete else end
    if failure is not None:
        raise failure
    return told
