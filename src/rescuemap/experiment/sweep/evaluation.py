"""The one evaluation of a sweep's task, and which way each of its metrics is better.

:func:`evaluate` builds a task's reference map (the ideal readings, the ideal sensor model) and its test map
(the noisy readings) and measures them. It is the experiment's run, :func:`rescuemap.experiment.work.run_one`
(the maps are not saved): a sweep measures what the experiment measures, and a metric the evaluation gains
reaches the sweep's records, ``sweep.json`` and its report with no change here. Every number of the run's
record but its identity and its timings is a metric, under the record's own key (``f1``, ``completeness``,
``pr_auc``, ``false_free_rate``, ``reference_f1``, ``abs_error_mean`` — the thesis's statistic, ``voxels``).

:data:`BETTER` says which way a metric is better, for the report's figures and comparisons, in the order the
report shows them; the report uses the metrics named here that the records hold (the others are in
``sweep.json`` and its tables only).
"""

from __future__ import annotations

import math
from typing import Any, Literal

from rescuemap.agent.scan import Scan
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.plan import RunKey
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.visibility import Visibility
from rescuemap.experiment.work import run_one

__all__ = ["BETTER", "Metrics", "evaluate", "metrics_of"]

#: A task's metrics by name (counts as ints); NaN where a figure is not defined (a map with no occupied voxel
#: has no distance).
Metrics = dict[str, float]

#: Which way each metric is better, in the order the report shows them: the test map against the true geometry
#: and the visible surface, then the thesis's statistic (mean |ΔP| from the reference map), then distances.
BETTER: dict[str, Literal["higher", "lower"]] = {
    "f1": "higher",
    "completeness": "higher",
    "precision": "higher",
    "pr_auc": "higher",
    "false_free_rate": "lower",
    "abs_error_mean": "lower",
    "f1_best": "higher",
    "recall_seen": "higher",
    "kl_to_reference": "lower",
    "chamfer_mean_m": "lower",
}

#: The keys of a run's record that say which run it is or how it was judged, not how good it is.
_IDENTITY = frozenset({
    "name", "arena_seed", "seed", "position", "sensor", "method", "variant", "sensor_model", "ir_angular_term",
    "threshold_operator", "threshold", "reference_error_model", "fusion",
})  # fmt: skip


def metrics_of(record: dict[str, Any]) -> Metrics:
    """The metrics in a run's record (as ``RunRecord.to_dict`` writes it): every number but the run's identity
    and the timings (``*seconds``); counts stay whole numbers."""
    return {
        k: v
        for k, v in record.items()
        if k not in _IDENTITY and "seconds" not in k and isinstance(v, int | float) and not isinstance(v, bool)
    }


def evaluate(config: ExperimentConfig, key: RunKey, scan: Scan, truth: Truth, vis: Visibility) -> Metrics:
    """The metrics of run ``key`` of ``config`` on ``scan``'s readings against ``truth`` and what the scan could
    see (``vis``).

    Raises:
        ConfigError: the scan holds no ideal readings, or the truth is on another grid than the maps.
    """
    metrics = metrics_of(run_one(config, key, scan, truth, vis).to_dict())
    return {k: (v if math.isfinite(v) else math.nan) for k, v in metrics.items()}  # an infinity is not a figure
