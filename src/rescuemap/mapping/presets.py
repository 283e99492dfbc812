"""Named settings of a map: the method a user gets by default, and the thesis's, one flag away.

* ``default``: log-odds fusion (OctoMap's clamps) with the sensor model chosen by measurement
  (:data:`~rescuemap.mapping.models.DEFAULT_MODEL` with a line's Region I its end point's voxel,
  :data:`~rescuemap.mapping.models.DEFAULT_LINE_BAND_SHARE`; the README's "Choosing the default sensor model"),
  a sonar sweep fused as the virtual line readings of its deconvolution (:data:`DEFAULT_DECONVOLUTION`,
  :mod:`rescuemap.mapping.deconvolve`; the README's "Beyond the ceiling: deconvolving the beam (session 10)":
  sonar F1 0.912 and fused 0.919 against 0.609 and 0.650 with cones), its occupied voxels those above 0.7
  (measured on the bags of ``tools/bag_targets.py``: at 0.5 a wide sonar's Region I arc, seen once and never
  carved, is exported wherever one reading put it; at 0.7 a voxel needs one strong or several agreeing hits);
* ``thesis``: the thesis's method, Bayes fusion by formula 4 with the prior 0.98, Murphy's model, the IR read
  on the beam's axis (our term: :attr:`~rescuemap.mapping.sensors.SensorSpec.angular_term`, the sensors'
  default): what the experiment's main runs use; occupied above 0.5;
* ``spread``: log-odds fusion with the ``spread`` model (:class:`~rescuemap.mapping.models.Spread`: the bounded
  model with its Region I evidence spread over the arc, for sonar rings of 15 to 30 degree beams), occupied
  above 0.7 as the default: the model is built for a threshold above one reading's evidence (an arc alone stays
  below it), and at 0.5 every arc seen once is exported again (the README's bag targets); cones, no
  deconvolution: the default of session 10.

A preset's ``deconvolve`` applies where a whole sweep of a sonar is fused at once (``rescuemap map-bag``,
:func:`~rescuemap.agent.build.build_map`, the experiment, ``rescuemap record --map-out``,
:meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_sweep`) and the map's fusion and model are the preset's
(:func:`preset_deconvolution`); one reading at a time (:meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_readings`,
a live stream) has no neighbours to deconvolve with and stays a cone.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from rescuemap.errors import ConfigError
from rescuemap.mapping.deconvolve import FOUR_RINGS_RAYS, THIN_BAND, Deconvolution
from rescuemap.mapping.models import DEFAULT_MODEL, ModelChoice, choice_name, resolve_model

__all__ = [
    "DEFAULT_DECONVOLUTION",
    "PRESETS",
    "Preset",
    "map_threshold",
    "occupied_threshold",
    "preset",
    "preset_deconvolution",
]

#: The default preset's deconvolution of a sonar sweep (the settings of :mod:`rescuemap.mapping.deconvolve`):
#: :data:`~rescuemap.mapping.deconvolve.THIN_BAND`, whose rays' free part stops two voxels above their plane, since
#: the default model's thin line band no longer holds the band's voxels against another ray's carving (the
#: README's "The false-free bound"), with at most four rings of rays a cone
#: (:data:`~rescuemap.mapping.deconvolve.FOUR_RINGS_RAYS`, session 13: more accurate than 400 rays, and within the
#: embedded CPU's 16 MHz).
DEFAULT_DECONVOLUTION = replace(THIN_BAND, max_rays=FOUR_RINGS_RAYS)


@dataclass(frozen=True)
class Preset:
    """A fusion method's name (:func:`~rescuemap.mapping.fusion.make_fusion`), a sensor model's name, the
    P(occupied) above which a voxel counts as occupied (``rescuemap export``'s default ``--threshold``), and the
    deconvolution a sonar sweep is fused with (None: its readings as cones; module doc).

    Raises:
        ConfigError: ``occupied_threshold`` is not within [0.5, 1).
    """

    method: str
    model: str
    occupied_threshold: float = 0.5
    deconvolve: Deconvolution | None = None

    def __post_init__(self) -> None:
        if not (0.5 <= self.occupied_threshold < 1.0):
            raise ConfigError(f"occupied_threshold must be within [0.5, 1), got {self.occupied_threshold!r}")


PRESETS: dict[str, Preset] = {
    "default": Preset("logodds", "default", occupied_threshold=0.7, deconvolve=DEFAULT_DECONVOLUTION),
    "thesis": Preset("bayes", "murphy"),
    "spread": Preset("logodds", "spread", occupied_threshold=0.7),
}


def preset(name: str) -> Preset:
    """The preset called ``name``.

    Raises:
        ConfigError: no preset has that name.
    """
    found = PRESETS.get(name)
    if found is None:
        raise ConfigError(f"unknown preset {name!r} (known: {', '.join(PRESETS)})")
    return found


def occupied_threshold(method: str, model_name: str) -> float:
    """The occupied threshold of the preset whose method and model a map has (its fusion's name and its model's
    name, :func:`~rescuemap.mapping.models.choice_name`, or ``default`` for the default preset's); 0.5, the usual
    one, for a map of no preset."""
    for p in PRESETS.values():
        # A preset's model is named by itself or, for the default preset's, by the model it stands for.
        names = (p.model, DEFAULT_MODEL) if p.model == "default" else (p.model,)
        if p.method == method and model_name in names:
            return p.occupied_threshold
    return 0.5


def map_threshold(method: str, model: ModelChoice) -> float:
    """The occupied threshold of a map made with fusion ``method`` and sensor ``model`` (a map's ``method`` and
    ``model``): what ``rescuemap export`` exports and ``rescuemap evaluate`` judges it at unless told otherwise."""
    return occupied_threshold(method, choice_name(model))


def preset_deconvolution(method: str, model: ModelChoice, *, max_occupied: float = 0.98) -> Deconvolution | None:
    """The deconvolution of the preset whose fusion method and sensor model a map has (its fusion's name, and
    one model equal to the preset's, :func:`~rescuemap.mapping.models.resolve_model` of its name at the map's
    ``max_occupied``): the default preset's for a log-odds map of the default model, None for any other map
    (the ``spread`` model with its whole line band, the thesis's, a table of models per sensor)."""
    for p in PRESETS.values():
        if (
            p.deconvolve is not None
            and p.method == method
            and model == resolve_model(p.model, max_occupied=max_occupied)
        ):
            return p.deconvolve
    return None
