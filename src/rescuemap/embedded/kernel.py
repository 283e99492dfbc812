"""The host side of the embedded mapping kernel (``kernel.asm``): configure it, feed it readings, read its
map.

:class:`KernelConfig` turns sensor specs, a resolution, the model's form and the store's key layout
(:class:`KeyLayout`, a mixed-radix number over a box of voxel indices) into the ``.const`` values of the
assembly (every real rounded once to Q16.16); :class:`EmbeddedMapper` is the robot's hardware abstraction
layer: it writes a reading, the pose and the PTZ angles into the peripheral words, runs the kernel's entry
point on the emulated CPU, and reads the point store back as voxel indices and probabilities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from importlib import resources
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from rescuemap.checks import check_array, check_int, check_positive, check_range
from rescuemap.embedded.assembler import Program, assemble
from rescuemap.embedded.fixedpoint import ONE, from_fixed, to_fixed
from rescuemap.embedded.machine import Machine, RunStats
from rescuemap.embedded.peripherals import pose_words
from rescuemap.errors import ArrayError, ConfigError, MachineError, ReadingError
from rescuemap.geometry.frames import PtzGeometry
from rescuemap.geometry.grid import check_resolution
from rescuemap.mapping.deconvolve import Deconvolution
from rescuemap.mapping.models import Bounded, ModelLike, Murphy, SensorModel, Spread, resolve_model
from rescuemap.mapping.sensors import IR, SONAR, SensorSpec

__all__ = [
    "BASE_Z_RANGE_M",
    "DECONV_WORDS_PER_STOP",
    "KERNEL_MODELS",
    "KEY_SPACE",
    "SPREAD_Q_MAX",
    "WORDS_PER_POINT",
    "DeconvolvingMapper",
    "EmbeddedMapper",
    "KernelConfig",
    "KernelPlane",
    "KeyLayout",
    "decode_keys",
    "default_key_box",
    "kernel_bounded",
    "kernel_deconvolution",
    "kernel_model",
    "kernel_no_return_shift",
    "kernel_source",
    "plane_cone_walk",
]

#: The store's sentinel keys (head and tail): every key lies strictly between them.
KEY_HEAD = -(1 << 31)
KEY_TAIL = (1 << 31) - 1
#: Keys left free next to each sentinel, so that a column's widened run (which may reach a few voxels past
#: the key box, see kernel.asm) never wraps around a 32-bit word.
KEY_GUARD = 1 << 16
#: Voxels the key box may hold: the 32-bit keys between the sentinels, less the two guards.
KEY_SPACE = KEY_TAIL - KEY_HEAD - 1 - 2 * KEY_GUARD
#: Largest |index| of the key box: voxel positions (Q16.16 voxel units) and a beam's reach past the box must
#: stay within a 32-bit word (+-32768 voxels).
INDEX_BOUND = 16383
#: Heights of base_link (m) whose beams the default key box holds, in any attitude of the robot and at any pan
#: and tilt (project choice: a ground robot within half a metre of the floor plane z = 0).
BASE_Z_RANGE_M = (-0.5, 0.5)
#: Words of data memory per stored slot (a point, or a column's sentinel): key, probability, next, previous.
WORDS_PER_POINT = 4
#: Slots the store keeps for itself: the thesis's head (0), the tail (1), the sentinel of a column not stored (2).
RESERVED_SLOTS = 3
#: Knuth's multiplicative hash constant: the column table's hash is the top bits of colkey times it (32 bits).
HASH_MULTIPLIER = 2654435761
#: The models the kernel implements, exactly these classes (a subclass may change the formula): the book's,
#: its bounded form, and the bounded form spread over the arc.
KERNEL_MODELS: tuple[type[SensorModel], ...] = (Murphy, Bounded, Spread)
#: Largest ``A sin(beta) / footprint`` of the spread model at the max range: its square, n - 1, and the
#: kernel's 2 (n - 1) x stay far inside a Q16.16 word (< 32768).
SPREAD_Q_MAX = 128.0


def kernel_no_return_shift(weight: float) -> int:
    """``k`` of a no-return weight ``2^-k`` (the kernel weights a no-return by shifting, at no cost per voxel).

    Raises:
        ConfigError: ``weight`` is not one of 1, 1/2, 1/4, ... 2^-15.
    """
    for k in range(16):
        if weight == 2.0**-k:
            return k
    raise ConfigError(f"the embedded kernel weights a no-return by 2^-k (1, 0.5, 0.25, ... 2^-15), not {weight}")


def kernel_model(
    model: ModelLike, *, free_falloff: bool | None = None, line_band_share: float | None = None
) -> Murphy | Spread:
    """The model ``model`` names (or ``model`` itself, ``default`` included) if the kernel runs it, checked;
    ``free_falloff`` True or False and ``line_band_share`` in [0, 1] set the spread model's (None keeps the
    model's own, so ``spread`` is ``Spread()``'s default).

    The kernel implements exactly :data:`KERNEL_MODELS`: Murphy's model with a no-return weight of 1 (a
    no-return carves with P capped at 0.5), its bounded form and the spread model with any weight ``2^-k``,
    either ``free_falloff`` and any ``line_band_share``. A subclass of one of them is refused: it may change the
    formula the kernel would not follow.

    Raises:
        ConfigError: the model is unknown, is not one of those classes, or has a no-return weight the kernel
            cannot run; ``free_falloff`` or ``line_band_share`` is given for a model other than spread, or out
            of range.
    """
    chosen = resolve_model(model)
    given: dict[str, Any] = {"free_falloff": free_falloff, "line_band_share": line_band_share}
    given = {k: v for k, v in given.items() if v is not None}
    if given:
        if not isinstance(chosen, Spread):
            raise ConfigError(f"{next(iter(given))} is a parameter of the spread model, not of {chosen.name!r}")
        chosen = replace(chosen, **given)
    if type(chosen) not in KERNEL_MODELS or not isinstance(chosen, Murphy | Spread):
        names = ", ".join(c.name for c in KERNEL_MODELS)
        raise ConfigError(
            f"the embedded kernel implements the {names} models, not {chosen.name!r} ({type(chosen).__qualname__})"
        )
    w = chosen.no_return_weight
    if type(chosen) is Murphy and w != 1.0:
        raise ConfigError(f"the embedded kernel carves the book's no-returns with weight 1, not {w} ({chosen.name!r})")
    kernel_no_return_shift(w)
    return chosen


def kernel_bounded(model: ModelLike) -> bool:
    """Whether the kernel runs ``model`` in the bounded form (``bounded``, and ``spread``, which is the bounded
    form with its cone's Region I spread over the arc); else the book's.

    Raises:
        ConfigError: as :func:`kernel_model`.
    """
    return type(kernel_model(model)) is not Murphy


def kernel_source(*, deconvolve: bool = False) -> str:
    """The text of ``kernel.asm``, the kernel's commented assembly; with ``deconvolve``, ``deconvolve.asm``
    appended (the sonar's deconvolution, which uses the kernel's routines) and the plane cone's walk
    (:func:`plane_cone_walk`)."""
    pkg = resources.files("rescuemap.embedded")
    kernel = pkg.joinpath("kernel.asm").read_text(encoding="utf-8")
    if not deconvolve:
        return kernel
    return kernel + pkg.joinpath("deconvolve.asm").read_text(encoding="utf-8") + plane_cone_walk(kernel)


#: kernel.asm's cone enumeration, renamed for the plane cone's walk (its names, as whole words).
_WALK_NAMES = {"cone_build": "pc_build", "cone_slice": "pc_slice", "cone_col_step": "pc_col_step",
               "cone_column": "pc_column", "cone_vstep": "pc_vstep"}  # fmt: skip


def plane_cone_walk(kernel: str) -> str:
    """The plane cone's walk of the cone-and-ball (``deconvolve.asm``, "THE PLANE CONE"): ``kernel.asm``'s
    ``cone_build``, ``cone_slice``, ``cone_col_step`` and ``cone_column`` copied under ``pc_`` names (the same
    columns, runs and exact test, so the enumeration is the kernel's own, not a second one), the column's run
    preceded by ``pc_run`` (the height of its first voxel) and stepping by ``pc_vstep``; ``cone_slice_y`` and the
    run's refinement are shared.

    Raises:
        AssemblyError: ``kernel`` does not have the cone enumeration in the layout this copy expects.
    """
    import re

    from rescuemap.errors import AssemblyError

    def cut(text: str, start: str, end: str) -> tuple[int, int]:
        a, b = text.find(start), text.find(end)
        if a < 0 or b < a:
            raise AssemblyError(f"kernel.asm: the plane cone's walk needs {start.strip()!r} before {end.strip()!r}")
        return a, b

    a, b = cut(kernel, "\n; cone_build:", "\ncone_vstep:")
    block = kernel[a:b]
    y0, y1 = cut(block, "\n; cone_slice_y:", "\ncone_col_step:")
    block = block[:y0] + block[y1:]  # cone_slice_y stays shared
    block = re.sub(r"\b(" + "|".join(_WALK_NAMES) + r")\b", lambda m: _WALK_NAMES[m.group(1)], block)
    loop = "    wle key key1 pc_vstep"
    if block.count(loop) != 1:
        raise AssemblyError("kernel.asm: the plane cone's walk needs cone_column's one run loop")
    block = block.replace(loop, "    call pc_run             ; the first voxel's height (plane cone)\n" + loop)
    head = "\n; ---- the plane cone's walk: kernel.asm's cone enumeration under pc_ names (kernel.py) ----"
    return head + block


#: The deconvolution's settings deconvolve.asm implements (any other must keep its default).
KERNEL_DECONVOLUTION = frozenset(
    {"refine", "max_incidence_deg", "radius_half_angles", "origin_tol_m", "max_neighbours", "fit_offset", "max_rays",
     "error_scale", "grazing_voxels", "anchor_tol_m", "form"}
)  # fmt: skip
#: Data words a buffered raster stop takes in the deconvolution's ring buffer (origin 3, axis 3, reading, status).
DECONV_WORDS_PER_STOP = 8


def kernel_deconvolution(settings: Deconvolution | None = None) -> Deconvolution:
    """The deconvolution the kernel runs for ``settings`` (``Deconvolution()`` if None), checked: every setting
    as the desktop's, the refinement included (``refine`` Gauss-Newton steps with an analytic Jacobian where the
    desktop differentiates numerically, and the anchoring); ``refine`` 0 is the first-order plane.

    Raises:
        ConfigError: ``settings`` fits the range offset (``fit_offset``), which the kernel does not, or sets a
            setting the kernel does not know (one added to :class:`Deconvolution` after it) to other than its
            default.
    """
    chosen = settings if settings is not None else Deconvolution()
    if not isinstance(chosen, Deconvolution):
        raise ConfigError(f"deconvolve must be a Deconvolution, got {chosen!r}")
    if chosen.fit_offset:
        raise ConfigError("the embedded kernel's plane fits no range offset (deconvolution fit_offset true)")
    default = type(chosen)().to_dict()
    unknown = sorted(k for k, v in chosen.to_dict().items() if k not in KERNEL_DECONVOLUTION and v != default[k])
    if unknown:
        raise ConfigError(f"the embedded kernel does not run the deconvolution setting(s) {', '.join(unknown)}")
    return chosen


def _rays_for(rings: int) -> int:
    """Sub-directions of a cone on ``rings`` rings (the axis and 6 i on ring i: :mod:`rescuemap.mapping.deconvolve`)."""
    return 1 + 3 * rings * (rings + 1)


def _q(x: float) -> int:
    """The Q16.16 word of a real."""
    return int(to_fixed(x))


def _wrap32(x: int) -> int:
    return ((x - KEY_HEAD) & 0xFFFFFFFF) + KEY_HEAD


Box = tuple[tuple[int, int], tuple[int, int], tuple[int, int]]


@dataclass(frozen=True)
class KeyLayout:
    """The kernel's voxel keys: a mixed-radix number over a box of voxel indices, in one 32-bit word.

    ``key = KLO + ((i - imin) NJ + (j - jmin)) NK + (k - kmin)`` with ``KLO = KEY_HEAD + 1 + KEY_GUARD``: keys
    sort like (i, j, k) and the kernel forms them as ``i NJK + j NK + k + KOFF`` in wrapping arithmetic.

    Attributes:
        box: ((imin, imax), (jmin, jmax), (kmin, kmax)), inclusive voxel index ranges.

    Raises:
        ConfigError: ``box`` is not three integer pairs with ``-16383 <= lowest < highest <= 16383``, or holds
            more voxels than the keys of a 32-bit word (:data:`KEY_SPACE`).
    """

    box: Box

    def __post_init__(self) -> None:
        if len(self.box) != 3 or any(len(axis) != 2 for axis in self.box):
            raise ConfigError(f"key_box must be three (lowest, highest) index pairs, got {self.box!r}")
        for name, (lo, hi) in zip("ijk", self.box, strict=True):
            if not (isinstance(lo, int) and isinstance(hi, int)):
                raise ConfigError(f"key_box {name} range must be integers, got ({lo!r}, {hi!r})")
            if not (-INDEX_BOUND <= lo < hi <= INDEX_BOUND):
                raise ConfigError(
                    f"key_box {name} range must satisfy -{INDEX_BOUND} <= lowest < highest <= {INDEX_BOUND}, "
                    f"got ({lo}, {hi})"
                )
        if self.cells > KEY_SPACE:
            raise ConfigError(f"key_box holds {self.cells:,} voxels, more than the {KEY_SPACE:,} keys of a 32-bit word")

    @property
    def sizes(self) -> tuple[int, int, int]:
        """(NI, NJ, NK): voxels along each axis."""
        (i0, i1), (j0, j1), (k0, k1) = self.box
        return i1 - i0 + 1, j1 - j0 + 1, k1 - k0 + 1

    @property
    def cells(self) -> int:
        """Voxels in the box."""
        ni, nj, nk = self.sizes
        return ni * nj * nk

    @property
    def lowest_key(self) -> int:
        """KLO, the key of (imin, jmin, kmin)."""
        return KEY_HEAD + 1 + KEY_GUARD

    def defines(self) -> dict[str, int]:
        """The key constants of ``kernel.asm`` (32-bit words)."""
        (i0, i1), (j0, j1), (k0, k1) = self.box
        _, nj, nk = self.sizes
        return {
            "NJK": nj * nk,
            "NK": nk,
            "KOFF": _wrap32(self.lowest_key - i0 * nj * nk - j0 * nk - k0),
            "KHEAD": KEY_HEAD,
            "IMIN": i0 << 16,
            "IMAX": i1 << 16,
            "JMIN": j0 << 16,
            "JMAX": j1 << 16,
            "KMIN": k0 << 16,
            "KMAX": k1 << 16,
        }

    def encode(self, ijk: NDArray[np.int64]) -> NDArray[np.int64]:
        """Keys (n,) of voxel indices (n, 3) inside the box.

        Raises:
            ArrayError: ``ijk`` is not (n, 3) integers, or holds an index outside the box.
        """
        a = check_array("voxel indices", ijk, (None, 3), dtype=np.int64)
        lo = np.array([axis[0] for axis in self.box], dtype=np.int64)
        hi = np.array([axis[1] for axis in self.box], dtype=np.int64)
        if a.size and not (np.all(a >= lo) and np.all(a <= hi)):
            raise ArrayError(f"voxel indices outside the key box {self.box}")
        _, nj, nk = self.sizes
        d = a - lo
        return np.asarray(self.lowest_key + (d[:, 0] * nj + d[:, 1]) * nk + d[:, 2], dtype=np.int64)

    def decode(self, keys: NDArray[np.int64]) -> NDArray[np.int64]:
        """Voxel indices (n, 3) of keys (n,)."""
        d = np.asarray(keys, dtype=np.int64) - self.lowest_key
        _, nj, nk = self.sizes
        lo = np.array([axis[0] for axis in self.box], dtype=np.int64)
        return np.stack([d // (nj * nk), (d // nk) % nj, d % nk], axis=1) + lo


def decode_keys(keys: NDArray[np.int64], layout: KeyLayout) -> NDArray[np.int64]:
    """Voxel indices (n, 3) of kernel keys (n,) in ``layout``."""
    return layout.decode(keys)


def _beam_reach_voxels(resolution_m: float, sonar: SensorSpec) -> float:
    """How far past its origin the kernel's range check lets a beam reach (voxels): L (1 + tan(beta)) + 1
    for the longest L (a reading just below R: A + E(A) + res/2), plus two voxels for rounding."""
    longest = (sonar.max_range_m + sonar.max_error_m) / resolution_m + 0.5
    return longest * (1.0 + math.tan(sonar.half_angle_rad)) + 3.0


def default_key_box(resolution_m: float, sonar: SensorSpec, ir: SensorSpec, ptz: PtzGeometry) -> Box:
    """The key box of a robot on the floor: it holds every beam of a robot whose base_link height is within
    :data:`BASE_Z_RANGE_M`, in any attitude and at any pan and tilt, and as much of the horizontal plane around
    the origin as the rest of the 32-bit keys allow (a square centred on the origin).

    Raises:
        ConfigError: ``resolution_m`` is outside [1 mm, 1 m], or so fine that the beams' heights need more
            than :data:`INDEX_BOUND` voxels.
    """
    res = check_resolution(resolution_m)
    reach = _beam_reach_voxels(res, sonar)
    # The sensor origins are within |ptz| + |mount| of base_link whatever the attitude and the PTZ angles.
    offset = float(np.linalg.norm(ptz.ptz_xyz_m)) + max(
        float(np.linalg.norm(sonar.mount_xyz_m)), float(np.linalg.norm(ir.mount_xyz_m))
    )
    kmin = math.floor((BASE_Z_RANGE_M[0] - offset) / res - reach)
    kmax = math.ceil((BASE_Z_RANGE_M[1] + offset) / res + reach)
    if -kmin > INDEX_BOUND or kmax > INDEX_BOUND:
        raise ConfigError(f"resolution_m {resolution_m} is too fine for the kernel's key box")
    nk = kmax - kmin + 1
    side = min(math.isqrt(KEY_SPACE // nk), 2 * INDEX_BOUND + 1)
    imin = -(side // 2)
    return (imin, imin + side - 1), (imin, imin + side - 1), (kmin, kmax)


@dataclass(frozen=True)
class KernelConfig:
    """Parameters of the kernel, as the assembly's constants.

    Attributes:
        resolution_m: voxel edge (m); its inverse is held in Q16.16 (exact for 0.02 and 0.01 m).
        capacity: slots the store can hold (4 words each): the points, and one sentinel per column.
        columns: entries of the store's column hash table (a power of two; 2 words each); it holds at most
            ``columns // 2`` columns. None: the smallest power of two >= ``capacity / 4`` (16 at least), room
            for a column per 8 slots (a worst-case cone at 0.02 m stores about 5.5 points per column).
        sonar, ir: the sensors (max range, error at max range, half angle, mount): both must have the same
            max range and error (one model constant each in the kernel, as in the thesis's Table 10).
        max_occupied: cap of Region I; prior: P_-1 of a voxel never seen (thesis: max_occupied).
        ptz: where the pan-tilt unit sits on the robot.
        bounded: the bounded form of the model (the desktop's ``bounded=True``, see
            :mod:`rescuemap.mapping.sensor_model`); the book's by default.
        key_box: ((imin, imax), (jmin, jmax), (kmin, kmax)) voxel indices the store's keys hold; None gives
            :func:`default_key_box`.
        no_return_weight: how strongly a no-return carves (the models' ``no_return_weight``): 1, or with
            ``bounded`` any ``2^-k``.
        footprint_m: with ``bounded``, the spread model's footprint (m; :class:`~rescuemap.mapping.models.
            Spread`): the cone's Region I keeps 1/n of its odds in favour, n = 1 + (A sin(beta) / footprint)^2;
            None (the default) is no spread. :meth:`for_model` sets it, and the model's other fields, from a
            model.
        free_falloff: with ``footprint_m``, the spread model's ``free_falloff``: a cone's Region II keeps the
            angular fall-off (True, the default) or takes the angular term 1 (False: no alpha, fewer
            instructions a voxel; ``FLAT2`` in ``kernel.asm``).
        deconvolve: the sonar's deconvolution (``deconvolve.asm``; settings :func:`kernel_deconvolution` accepts),
            or None (the default): no deconvolution, the kernel alone. Its ``form`` (:attr:`deconvolve_form`)
            picks how a deconvolved echo is fused: its virtual rays, or its plane cone (``PCONE``).
        ring_size: with ``deconvolve``, the ring buffer's entries (a power of two, 8 words each): it must hold a
            stop's neighbours on both sides (a serpentine raster of W stops a row: 4 W + 5 entries).
        line_band_share: with ``footprint_m``, the spread model's ``line_band_share`` ``s`` in [0, 1]: a line's
            Region I is ``|r - A| <= s E`` (the end point's voxel always), Region II still ends at ``A - E`` and
            the voxels between are not touched (``LBS`` in ``kernel.asm``, held in Q16.16); 1 (the whole band)
            by default.

    Raises:
        ConfigError: a field is out of range, the sensors are not a cone and a line sharing max range and
            error (> 0), a mount or the PTZ is off the plane y = 0, or ``key_box`` is not a valid
            :class:`KeyLayout` box, or ``no_return_weight`` is not one the kernel runs, or ``footprint_m`` is
            given without ``bounded``, or so small that ``R sin(beta) / footprint`` exceeds
            :data:`SPREAD_Q_MAX`, or ``free_falloff`` is not a bool, or False without ``footprint_m``, or
            ``line_band_share`` is not within [0, 1], or below 1 without ``footprint_m``.
    """

    resolution_m: float = 0.02
    capacity: int = 65536
    columns: int | None = None
    sonar: SensorSpec = SONAR
    ir: SensorSpec = IR
    max_occupied: float = 0.98
    prior: float = 0.98
    ptz: PtzGeometry = field(default_factory=PtzGeometry)
    bounded: bool = False
    key_box: Box | None = None
    no_return_weight: float = 1.0
    footprint_m: float | None = None
    free_falloff: bool = True
    line_band_share: float = 1.0
    deconvolve: Deconvolution | None = None
    ring_size: int = 512

    def __post_init__(self) -> None:
        check_resolution(self.resolution_m)
        if not (self.resolution_m >= 0.005):
            raise ConfigError(f"resolution_m must be >= 0.005 for the kernel, got {self.resolution_m}")
        check_int("capacity", self.capacity, 1, 1 << 24)
        if self.columns is not None:
            check_int("columns", self.columns, 16, 1 << 24)
            if self.columns & (self.columns - 1):
                raise ConfigError(f"columns must be a power of two (the hash table's size), got {self.columns}")
        check_range("max_occupied", self.max_occupied, 0.0, 1.0)
        check_range("prior", self.prior, 1e-4, 1.0 - 1e-4)
        if self.sonar.kind != "cone" or self.ir.kind != "line":
            raise ConfigError("sonar must be a cone sensor and ir a line sensor")
        if (self.sonar.max_range_m, self.sonar.max_error_m) != (self.ir.max_range_m, self.ir.max_error_m):
            raise ConfigError("sonar and ir must share max_range_m and max_error_m in the kernel")
        if not self.ir.max_error_m > 0.0:
            # The kernel's line has the crossing's rule alone (Region I where t1 > A - E); the desktop's line also
            # makes the end point's voxel Region I, which with E = 0 is the only one the rule can miss (a reading
            # ending on a voxel face): with E > 0 the two agree, and the cross-check's tolerance needs E.
            raise ConfigError(
                f"the kernel needs sensors with an error (max_error_m > 0, got {self.ir.max_error_m}): with E = 0 its "
                "line would leave a reading that ends on a voxel face without an occupied voxel"
            )
        if self.ir.mount_xyz_m[1] != 0.0 or self.sonar.mount_xyz_m[1] != 0.0:
            raise ConfigError("the kernel assumes sensors mounted at y = 0 on the tilt link")
        if self.ptz.ptz_xyz_m[1] != 0.0:
            raise ConfigError("the kernel assumes the PTZ at y = 0 on base_link")
        if not self.ir.angular_term:
            raise ConfigError("the kernel implements the IR's angular term as 1 (angular_term=True)")
        if not isinstance(self.bounded, bool):
            raise ConfigError(f"bounded must be True or False, got {self.bounded!r}")
        if self.key_box is not None:
            KeyLayout(self.key_box)  # raises ConfigError naming the bad range
        kernel_no_return_shift(self.no_return_weight)
        if self.no_return_weight != 1.0 and not self.bounded:
            raise ConfigError(f"no_return_weight {self.no_return_weight} needs the bounded form (bounded=True)")
        if self.footprint_m is not None:
            if not self.bounded:
                raise ConfigError("footprint_m (the spread model) needs the bounded form (bounded=True)")
            check_positive("footprint_m", self.footprint_m)
            q = self.sonar.max_range_m * math.sin(self.sonar.half_angle_rad) / self.footprint_m
            if not q <= SPREAD_Q_MAX:
                raise ConfigError(
                    f"footprint_m {self.footprint_m} is too small for the kernel: R sin(beta) / footprint_m = "
                    f"{q:.4g} exceeds {SPREAD_Q_MAX:g} (n - 1 would leave its Q16.16 word)"
                )
        if not isinstance(self.free_falloff, bool):
            raise ConfigError(f"free_falloff must be True or False, got {self.free_falloff!r}")
        if not self.free_falloff and self.footprint_m is None:
            # The desktop has the variant for the spread model only: the cross-check needs its twin.
            raise ConfigError(
                "free_falloff=False (Region II without the angular fall-off) is the spread model's: "
                "it needs footprint_m"
            )
        check_range("line_band_share", self.line_band_share, 0.0, 1.0)
        if self.deconvolve is not None:
            kernel_deconvolution(self.deconvolve)  # raises ConfigError for what the kernel does not run
        check_int("ring_size", self.ring_size, 8, 1 << 16)
        if self.ring_size & (self.ring_size - 1):
            raise ConfigError(f"ring_size must be a power of two (the ring buffer's mask), got {self.ring_size}")
        if self.line_band_share != 1.0 and self.footprint_m is None:
            raise ConfigError(
                f"line_band_share {self.line_band_share} (a thinner line band) is the spread model's: it needs "
                "footprint_m"
            )

    @classmethod
    def for_model(cls, model: ModelLike, **fields: Any) -> KernelConfig:
        """The configuration that runs ``model`` (:func:`kernel_model`), with ``fields`` for the rest.

        Raises:
            ConfigError: the kernel does not run ``model``; ``fields`` sets a field the model sets (``bounded``,
                ``max_occupied``, ``no_return_weight``, ``footprint_m``, ``free_falloff``,
                ``line_band_share``), or is out of range.
        """
        chosen = kernel_model(model)
        own = {"bounded", "max_occupied", "no_return_weight", "footprint_m", "free_falloff", "line_band_share"}
        clash = sorted(own & set(fields))
        if clash:
            raise ConfigError(f"the model {chosen.name!r} sets {', '.join(clash)}: give them in the model")
        return cls(
            bounded=type(chosen) is not Murphy,
            max_occupied=chosen.max_occupied,
            no_return_weight=chosen.no_return_weight,
            footprint_m=chosen.footprint_m if isinstance(chosen, Spread) else None,
            free_falloff=chosen.free_falloff if isinstance(chosen, Spread) else True,
            line_band_share=chosen.line_band_share if isinstance(chosen, Spread) else 1.0,
            **fields,
        )

    @property
    def model(self) -> SensorModel:
        """The desktop's model this configuration runs (:mod:`rescuemap.mapping.models`)."""
        if self.footprint_m is not None:
            return Spread(
                no_return_weight=self.no_return_weight,
                max_occupied=self.max_occupied,
                footprint_m=self.footprint_m,
                free_falloff=self.free_falloff,
                line_band_share=self.line_band_share,
            )
        if self.bounded:
            return Bounded(max_occupied=self.max_occupied, no_return_weight=self.no_return_weight)
        return Murphy(max_occupied=self.max_occupied)

    @property
    def hash_entries(self) -> int:
        """Entries of the column hash table (:attr:`columns`, or its default)."""
        if self.columns is not None:
            return self.columns
        return max(16, 1 << max(0, math.ceil(math.log2(self.capacity / 4))))

    @property
    def spread_q(self) -> float:
        """sin(beta) / footprint (1/m), the spread model's n = 1 + (A spread_q)^2; 0 without spread."""
        if self.footprint_m is None:
            return 0.0
        return math.sin(self.sonar.half_angle_rad) / self.footprint_m

    @property
    def keys(self) -> KeyLayout:
        """The layout of the store's keys."""
        box = self.key_box
        if box is None:
            box = default_key_box(self.resolution_m, self.sonar, self.ir, self.ptz)
        return KeyLayout(box)

    def spec(self, sensor: str) -> SensorSpec:
        """The spec of ``sensor`` (``sonar`` or ``ir``).

        Raises:
            ConfigError: ``sensor`` is neither.
        """
        if sensor == "sonar":
            return self.sonar
        if sensor == "ir":
            return self.ir
        raise ConfigError(f"sensor must be sonar or ir, got {sensor!r}")

    @property
    def column_shift(self) -> int:
        """log2 of the length unit of the column quadratic, so that lengths / 2^shift stay below 128."""
        longest = (self.sonar.max_range_m * 1.02 + self.resolution_m) / self.resolution_m
        return max(0, math.ceil(math.log2(longest / 128.0)))

    def model_defines(self) -> dict[str, int]:
        """The model's constants (see NUMBERS in ``kernel.asm``): Region II P = F2 - s, Region I
        P = OCC0 + x / (n - 2 (n - 1) x), x = s OCC, with s the mean of the terms shifted right by SSH - 1 more
        bits and n = 1 + (A SPQ)^2 (1 unless the spread model's SPQ is set); FLAT2 -1 gives a cone's Region II
        the angular term 1 (``free_falloff`` False), 0 keeps the fall-off; LBS is the line's band share."""
        maxocc = _q(self.max_occupied)
        spread = {"SPQ": _q(self.spread_q), "FLAT2": 0 if self.free_falloff else -1, "LBS": _q(self.line_band_share)}
        if self.bounded:
            # (1 - m)/2 = 1/2 - m/2 and 1/2 + m (max_occ - 1/2) = 1/2 + (m/2)(2 max_occ - 1): OCC is exact
            # against the book's rounded MAXOCC.
            nrk = kernel_no_return_shift(self.no_return_weight)
            return {"SSH": 2, "F2": ONE // 2, "OCC": 2 * maxocc - ONE, "OCC0": ONE // 2, "NRK": nrk} | spread
        return {"SSH": 1, "F2": ONE, "OCC": maxocc, "OCC0": 0, "NRK": 0} | spread

    def defines(self) -> dict[str, int]:
        """The ``.const`` values of ``kernel.asm`` for this configuration (Q16.16 words)."""
        beta = self.sonar.half_angle_rad
        values = {
            "CAP": self.capacity,
            "HCAP": self.hash_entries,
            "HMASK": self.hash_entries - 1,
            "HSH": 32 - self.hash_entries.bit_length() + 1,
            "COLCAP": self.hash_entries // 2,
            "HMUL": _wrap32(HASH_MULTIPLIER),
            "INVRES": _q(1.0 / self.resolution_m),
            "RMAX": _q(self.sonar.max_range_m),
            "EMAX": _q(self.sonar.max_error_m),
            "COTB": _q(1.0 / math.tan(beta)),
            "INVB": _q(1.0 / beta),
            "TANB": _q(math.tan(beta)),
            "SINB": _q(math.sin(beta)),
            "COSB": _q(math.cos(beta)),
            "MAXOCC": _q(self.max_occupied),
            "PRIOR": _q(self.prior),
            "NPRIOR": ONE - _q(self.prior),
            "PTZX": _q(self.ptz.ptz_xyz_m[0]),
            "PTZZ": _q(self.ptz.ptz_xyz_m[2]),
            "SONAR_MX": _q(self.sonar.mount_xyz_m[0]),
            "SONAR_MZ": _q(self.sonar.mount_xyz_m[2]),
            "IR_MX": _q(self.ir.mount_xyz_m[0]),
            "IR_MZ": _q(self.ir.mount_xyz_m[2]),
            "QSH": self.column_shift,
        }
        return values | self.model_defines() | self.keys.defines() | self.deconvolve_defines()

    def deconvolve_defines(self) -> dict[str, int]:
        """The constants of ``deconvolve.asm`` (none without ``deconvolve``): the settings in the kernel's units
        (lengths in voxels, angles in radians, the offsets' spread in half angles squared)."""
        dc = self.deconvolve
        if dc is None:
            return {}
        beta = self.sonar.half_angle_rad
        rings = 0
        while 1 + 3 * (rings + 1) * (rings + 2) <= dc.max_rays:
            rings += 1
        return {
            "RSIZE": self.ring_size,
            "RMASK": self.ring_size - 1,
            "NBMAX": dc.max_neighbours,
            "COSRAD": _q(math.cos(dc.radius_half_angles * beta)),
            "OTOL": _q(dc.origin_tol_m / self.resolution_m),
            "TANMI": _q(math.tan(math.radians(dc.max_incidence_deg))),
            "SPRMIN": _q((dc.radius_half_angles / 8.0) ** 2),
            "BETA": _q(beta),
            "TWOPI": _q(2.0 * math.pi),
            "RCAP": rings,
            "EBAND": _q(0.5 + math.sqrt(3.0) / 2.0),
            "CMARG": _q(0.5),
            "ESCALE": _q(dc.error_scale),
            "GRAZE": _q(dc.grazing_voxels),
            "CMIN": _q(0.2),
            "REFINE": dc.refine,
            "ANCH": _q(dc.anchor_tol_m / self.resolution_m),
            "RLOG": _rays_for(rings),
            "RLOGW": 5 * _rays_for(rings),
            "PCONE": int(self.deconvolve_form == "plane_cone"),
            "PSH": self.column_shift + 1,
            "PCBALL": _q(2.5),
        }

    @property
    def deconvolve_form(self) -> str | None:
        """The deconvolved echo's form (``Deconvolution.form``): ``rays`` (the virtual rays, each a line reading)
        or ``plane_cone`` (one reading over the cone's voxels, ``deconvolve.asm``); None without ``deconvolve``."""
        if self.deconvolve is None:
            return None
        return self.deconvolve.form

    def program(self) -> Program:
        """The kernel assembled for this configuration (with ``deconvolve.asm`` when it deconvolves)."""
        return assemble(
            kernel_source(deconvolve=self.deconvolve is not None), source="kernel.asm", defines=self.defines()
        )


class EmbeddedMapper:
    """The kernel running on the emulated CPU, with its point store kept between readings."""

    def __init__(self, config: KernelConfig | None = None, *, program: Program | None = None) -> None:
        self.config = config if config is not None else KernelConfig()
        self.program = program if program is not None else self.config.program()
        self.machine = Machine(self.program)
        self.init_stats = self.machine.run("store_init")

    def reading(
        self,
        sensor: Literal["sonar", "ir"],
        distance_m: float,
        xyz_m: tuple[float, float, float],
        rpy_rad: tuple[float, float, float],
        pan_rad: float,
        tilt_rad: float,
        *,
        engine: Literal["numba", "python"] = "numba",
    ) -> RunStats:
        """Fuse one reading (metres; >= max range is a no-return) taken at a robot pose and PTZ angles.

        The caller classifies readings first (REP 117): NaN, -Inf and out-of-range values have no place here.

        Raises:
            ConfigError: ``sensor`` is neither ``sonar`` nor ``ir``.
            ReadingError: ``distance_m`` is not within [0, max range] (NaN included).
            ArrayError: a coordinate or an angle of the pose is NaN.
            MachineError: the store is full, the beam leaves the key range, or the machine faults.
        """
        return self._run_reading(sensor, f"{sensor}_reading", distance_m, xyz_m, rpy_rad, pan_rad, tilt_rad, engine)

    def _run_reading(
        self,
        sensor: Literal["sonar", "ir"],
        entry: str,
        distance_m: float,
        xyz_m: tuple[float, float, float],
        rpy_rad: tuple[float, float, float],
        pan_rad: float,
        tilt_rad: float,
        engine: Literal["numba", "python"],
    ) -> RunStats:
        spec = self.config.spec(sensor)
        if not (0.0 <= distance_m <= spec.max_range_m):
            raise ReadingError(f"{sensor} reading must be within [0, {spec.max_range_m}] m, got {distance_m!r}")
        m = self.machine
        for name, value in pose_words(xyz_m, rpy_rad, pan_rad, tilt_rad).items():
            m.poke(name, value)
        m.poke(sensor, int(to_fixed(distance_m)))
        stats = m.run(entry, engine=engine)
        self._check_faults(sensor, xyz_m)
        return stats

    def _check_faults(self, sensor: str, xyz_m: tuple[float, float, float] | None = None) -> None:
        """Raise the machine's stop of the last run as an error (the flags the kernel sets before it halts)."""
        m = self.machine
        if m.peek("st_range"):
            m.poke("st_range", 0)
            (i0, i1), (j0, j1), (k0, k1) = self.config.keys.box
            res = self.config.resolution_m
            where = "" if xyz_m is None else f" from {xyz_m}"
            raise MachineError(
                f"the {sensor} beam{where} leaves the store's key range (i {i0}..{i1}, j {j0}..{j1}, "
                f"k {k0}..{k1} voxels of {res} m: x {i0 * res:.2f}..{(i1 + 1) * res:.2f}, "
                f"y {j0 * res:.2f}..{(j1 + 1) * res:.2f}, z {k0 * res:.2f}..{(k1 + 1) * res:.2f} m)"
            )
        full = m.peek("st_full")
        if full == 1:
            raise MachineError(
                f"the point store is full ({self.config.capacity} slots: {self.size} points and {self.columns} "
                "column sentinels)"
            )
        if full == 2:
            raise MachineError(
                f"the store's column table is full ({self.columns} columns in {self.config.hash_entries} entries)"
            )

    @property
    def columns(self) -> int:
        """Columns (i, j) in the store: entries of its hash table, one sentinel slot each."""
        return self.machine.peek("ncol")

    @property
    def size(self) -> int:
        """Points in the store."""
        return self.machine.peek("st_n") - RESERVED_SLOTS - self.columns

    def slots(self) -> NDArray[np.int64]:
        """Store slots (n,) of the points in ascending key order: the columns' lists one after the other, in the
        order of their keys (the thesis's one ordered list)."""
        m = self.machine
        used = m.array("st_key", m.peek("st_n"))[RESERVED_SLOTS:]
        points = np.flatnonzero(used != KEY_HEAD)
        return np.asarray(RESERVED_SLOTS + points[np.argsort(used[points], kind="stable")], dtype=np.int64)

    def points(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Voxel indices (n, 3) int64 and P(occupied) (n,) float64 of the stored points, in key order."""
        m = self.machine
        slots = self.slots()
        keys = m.array("st_key")[slots]
        p = from_fixed(m.array("st_p")[slots])
        return self.config.keys.decode(keys), p

    def sensor_frame(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The last reading's sensor origin (3,) in metres and unit axis (3,), as the kernel computed them."""
        m = self.machine
        origin = from_fixed([m.peek(n) for n in ("sx", "sy", "sz")]) * self.config.resolution_m
        axis = np.array([m.peek(n) for n in ("dx", "dy", "dz")], dtype=np.float64) / ONE
        return origin, axis

    @property
    def data_words(self) -> int:
        """Data memory the kernel and its store occupy (words), the store at its full capacity."""
        return self.program.data_words

    def words_in_use(self) -> int:
        """Data words in use: everything but the store's free slots (the column hash table counts whole: it
        is allocated at its size)."""
        free = self.program.sizes["st_key"] - self.machine.peek("st_n")
        return self.program.data_words - WORDS_PER_POINT * free


@dataclass(frozen=True)
class KernelPlane:
    """The local plane the kernel fitted for a buffered stop (``deconvolve.asm``), world frame.

    Attributes:
        valid: whether the stop was an echo (only those have a plane; the rest are zeros).
        fitted: whether a gradient was fitted (else the plane facing the axis).
        used: the neighbours that entered the fit; neighbours: all the stop's neighbours.
        normal: (3,) unit normal; distance_m: the plane's distance from the stop's origin; incidence_rad: psi;
            range_m: the plane's range at the axis (the reading, or the refined plane's d / cos(psi)).
        tangent_start: (3,) the unit gradient direction t0 (the rays' azimuth 0).
    """

    valid: bool
    fitted: bool
    used: int
    neighbours: int
    normal: NDArray[np.float64]
    distance_m: float
    incidence_rad: float
    tangent_start: NDArray[np.float64]
    range_m: float


class DeconvolvingMapper(EmbeddedMapper):
    """The kernel with the sonar's deconvolution (``deconvolve.asm``): :meth:`push` buffers a raster stop (a stop
    without an echo is fused as its cone there and then), :meth:`deconvolve` fuses a buffered stop's virtual rays, or
    with the form ``plane_cone`` its plane cone (an echo without a fitted plane: its cone; :meth:`rays` then
    logs none).

    Raises:
        ConfigError: ``config`` has no ``deconvolve``.
    """

    def __init__(self, config: KernelConfig, *, program: Program | None = None) -> None:
        if config.deconvolve is None:
            raise ConfigError("a deconvolving mapper needs KernelConfig.deconvolve")
        super().__init__(config, program=program)
        self.machine.run("dv_init")
        self.pushed = 0

    def push(
        self,
        distance_m: float,
        xyz_m: tuple[float, float, float],
        rpy_rad: tuple[float, float, float],
        pan_rad: float,
        tilt_rad: float,
        *,
        engine: Literal["numba", "python"] = "numba",
    ) -> RunStats:
        """Buffer one sonar stop (into entry ``pushed mod ring_size``); a no-return is fused as its cone.

        Raises:
            as :meth:`EmbeddedMapper.reading`.
        """
        stats = self._run_reading("sonar", "sonar_push", distance_m, xyz_m, rpy_rad, pan_rad, tilt_rad, engine)
        self.pushed += 1
        return stats

    def deconvolve(self, stop: int, *, engine: Literal["numba", "python"] = "numba") -> RunStats:
        """Fuse buffered stop number ``stop`` (its virtual rays or its plane cone; counted from the first push; it
        must still be in the buffer, and its neighbours too: the caller's raster order decides when).

        Raises:
            ConfigError: ``stop`` was not pushed or has left the buffer.
            MachineError: as :meth:`EmbeddedMapper.reading`.
        """
        if not (0 <= stop < self.pushed and self.pushed - stop <= self.config.ring_size):
            raise ConfigError(
                f"stop {stop} is not in the ring buffer ({self.pushed} pushed, {self.config.ring_size} entries)"
            )
        m = self.machine
        m.poke("dv_tgt", stop % self.config.ring_size)
        stats = m.run("sonar_deconvolve", engine=engine)
        self._check_faults("sonar")
        return stats

    def plane(self) -> KernelPlane:
        """The plane of the last :meth:`deconvolve`'s stop."""
        m = self.machine
        valid = m.peek("dvkst") == 1
        normal = np.array([m.peek(n) for n in ("dvnx", "dvny", "dvnz")], dtype=np.float64) / ONE
        t0 = np.array([m.peek(n) for n in ("dvt0x", "dvt0y", "dvt0z")], dtype=np.float64) / ONE
        return KernelPlane(
            valid=bool(valid),
            fitted=bool(m.peek("dv_fit")),
            used=m.peek("dv_cnt"),
            neighbours=m.peek("dv_nbn"),
            normal=normal,
            distance_m=float(from_fixed(m.peek("dv_d"))) * self.config.resolution_m,
            incidence_rad=float(from_fixed(m.peek("dv_psi"))),
            tangent_start=t0,
            range_m=float(from_fixed(m.peek("dvrax"))) * self.config.resolution_m,
        )

    def rays(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """The last :meth:`deconvolve`'s virtual rays as fused: unit directions (m, 3), ranges (m,) and Region I
        half widths (m,) in metres."""
        m = self.machine
        n = m.peek("dv_nlog")
        log = m.array("dv_log")[: 5 * n].reshape(n, 5).astype(np.float64) / ONE
        res = self.config.resolution_m
        return log[:, :3], log[:, 3] * res, log[:, 4] * res
