"""Validation at the boundary: helpers shared by the frozen configuration dataclasses and the array-taking API.

Each helper returns the value in canonical form or raises :class:`~rescuemap.errors.ConfigError` (for
:func:`check_array`, :class:`~rescuemap.errors.ArrayError`) with the field name and the offending value.
Range checks are written ``lo <= v <= hi`` so that NaN never passes.
"""

from __future__ import annotations

import math
import os
import zipfile
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.errors import ArrayError, ConfigError, MapFormatError

__all__ = [
    "check_array",
    "check_choice",
    "check_finite",
    "check_int",
    "check_positive",
    "check_range",
    "read_npz",
]


def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    return float(value)


def check_finite(name: str, value: Any) -> float:
    """Return ``value`` as a float.

    Raises:
        ConfigError: ``value`` is not a number (a bool is not one) or is NaN or infinite.
    """
    v = _as_float(name, value)
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be finite, got {v!r}")
    return v


def check_positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float.

    Raises:
        ConfigError: ``value`` is not a finite number, or not > 0 (>= 0 with ``allow_zero``).
    """
    v = check_finite(name, value)
    if not (v >= 0.0 if allow_zero else v > 0.0):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name} must be {bound}, got {v!r}")
    return v


def check_range(name: str, value: Any, lo: float, hi: float) -> float:
    """Return ``value`` as a float.

    Raises:
        ConfigError: ``value`` is not a number, or not ``lo <= value <= hi`` (NaN never is).
    """
    v = _as_float(name, value)
    if not (lo <= v <= hi):
        raise ConfigError(f"{name} must be within [{lo}, {hi}], got {v!r}")
    return v


def check_int(name: str, value: Any, lo: int, hi: int) -> int:
    """Return ``value`` as an int.

    Raises:
        ConfigError: ``value`` is not an integer (a bool or a float is not one), or not ``lo <= value <= hi``.
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    if not (lo <= value <= hi):
        raise ConfigError(f"{name} must be within [{lo}, {hi}], got {value!r}")
    return value


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """Return ``value`` as a str.

    Raises:
        ConfigError: ``value`` is not one of ``choices``.
    """
    if value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(choices)}; got {value!r}")
    return str(value)


def check_array(
    name: str,
    value: ArrayLike,
    shape: tuple[int | None, ...],
    *,
    dtype: type[np.generic] | np.dtype[Any] = np.float64,
    finite: bool = True,
) -> NDArray[Any]:
    """``value`` as a C-contiguous array of ``dtype`` with ``shape`` (``None`` matches any length on that axis).

    Raises:
        ArrayError: the value is not numeric, has another number of dimensions or another length on a fixed axis,
            or (``finite=True``) holds NaN or an infinity; the message names ``name`` and what was found.
    """
    try:
        arr = np.ascontiguousarray(value, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise ArrayError(f"{name} must be an array of {np.dtype(dtype).name}: {err}") from err
    want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
    if arr.ndim != len(shape) or any(s is not None and s != got for s, got in zip(shape, arr.shape, strict=False)):
        raise ArrayError(f"{name} must have shape {want}, got {arr.shape}")
    if finite and arr.dtype.kind in "fc" and arr.size and not np.isfinite(arr).all():
        bad = int(np.argmin(np.isfinite(arr).reshape(-1)))
        raise ArrayError(f"{name} must be finite, got {float(arr.reshape(-1)[bad])} at flat index {bad}")
    return arr


#: Deflate cannot expand data more than about 1032 times: a member that claims more is corrupt.
_MAX_DEFLATE_RATIO = 1100


#: Checks a member's declared ``(shape, fortran, dtype)`` before its data is read; raises the caller's error.
MemberCheck = Callable[[tuple[int, ...], bool, "np.dtype[Any]"], None]


def read_npy_member(p: Path, what: str, zf: zipfile.ZipFile, name: str, check: MemberCheck) -> NDArray[Any]:
    """Member ``name`` (without ``.npy``) of the ``.npz`` archive ``zf`` of file ``p`` (a ``what``, for messages),
    read only after its size in the zip, its ``.npy`` header and ``check(shape, fortran, dtype)`` (the caller's
    rules: dtype, shape) have passed, so that a damaged header cannot allocate what it claims. Little-endian and
    Fortran-ordered data come back as native C arrays.

    Raises:
        MapFormatError: naming ``p`` and the member: it claims more than deflate can give, its header is damaged,
            or its data is shorter or longer than its header declares (and whatever ``check`` raises).
        zipfile.BadZipFile, zlib.error, EOFError, OSError: the zip itself is damaged (the caller names the file).
    """
    info = zf.getinfo(f"{name}.npy")
    ratio = _MAX_DEFLATE_RATIO if info.compress_type == zipfile.ZIP_DEFLATED else 1
    if info.file_size > info.compress_size * ratio + 1024:
        raise MapFormatError(f"{p}: truncated or corrupt {what} (member {name} claims {info.file_size} bytes "
                             f"from {info.compress_size})")  # fmt: skip
    with zf.open(info) as f:
        try:
            version = np.lib.format.read_magic(f)
            if version not in ((1, 0), (2, 0)):
                raise ValueError(f"npy version {version[0]}.{version[1]}")
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, fortran, dtype = read(f)
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError):
            raise
        except Exception as err:  # numpy's header parser fails in many ways on a damaged header: all "corrupt"
            why = " ".join(str(err).split())  # numpy's own message runs over several lines
            raise MapFormatError(f"{p}: truncated or corrupt {what} (member {name}: {type(err).__name__}: "
                                 f"{why})") from err  # fmt: skip
        shape = tuple(int(n) for n in shape)
        if dtype.hasobject:  # never read without pickle, whatever the caller allows
            raise MapFormatError(f"{p}: {name} holds Python objects, a corrupt {what}")
        check(shape, bool(fortran), dtype)
        nbytes = math.prod(shape) * dtype.itemsize
        if info.file_size - f.tell() != nbytes:
            raise MapFormatError(f"{p}: truncated or corrupt {what} (member {name} declares {nbytes} bytes of data, "
                                 f"holds {info.file_size - f.tell()})")  # fmt: skip
        data = f.read(nbytes)
    if len(data) != nbytes:
        raise MapFormatError(f"{p}: truncated or corrupt {what} (member {name} ends after {len(data)} bytes)")
    # numpy writes a transposed array in Fortran order.
    return (
        np.frombuffer(data, dtype=dtype).astype(dtype.newbyteorder("=")).reshape(shape, order="F" if fortran else "C")
    )


def _npz_member(
    p: Path, what: str, zf: zipfile.ZipFile, name: str, want: tuple[str | None, int | None]
) -> NDArray[Any]:
    """Member ``name`` of ``zf`` (:func:`read_npy_member`), its declared dtype and number of dimensions checked
    against ``want``."""
    code, ndim = want

    def check(shape: tuple[int, ...], fortran: bool, dtype: np.dtype[Any]) -> None:
        got = "U" if dtype.kind == "U" else f"{dtype.kind}{dtype.itemsize}"
        if (code is not None and got != code) or (ndim is not None and len(shape) != ndim):
            dims = "" if ndim is None else f" of {ndim} dimension(s)"
            raise MapFormatError(f"{p}: {name} is {dtype}{shape}, a corrupt {what} (expected {code}{dims})")

    return read_npy_member(p, what, zf, name, check)


def read_npz(
    path: str | os.PathLike[str], what: str, members: Mapping[str, tuple[str | None, int | None]]
) -> tuple[dict[str, NDArray[Any]], list[str]]:
    """The ``members`` of the ``.npz`` archive ``path`` that it holds, by name, and the names of every member it
    holds, sorted; a member it lacks is left out (the caller names what is missing) and one not in ``members``
    is not read.

    ``members`` gives each one's dtype, as its kind and size in bytes (``"f8"``, ``"i8"``, ``"u1"``, ``"b1"``;
    ``"U"`` for text of any length; None: any but Python objects, for a caller that names the dtype it wants
    itself), and its number of dimensions (None: any). Unlike ``numpy.load``, every
    member's declared type, shape and size are checked against these and against the archive's own sizes before
    its data is read, so a damaged header cannot allocate what it claims, and a member of another type is
    refused rather than cast. ``what`` names the kind of file in messages (``"scan file"``).

    Raises:
        MapFormatError: naming ``path``: it does not exist, is a folder or cannot be read, is not an ``.npz``, is
            truncated or corrupt (a damaged zip or deflate stream, an unknown compression), or a member has another
            type, number of dimensions or size than it declares.
    """
    p = Path(path)
    try:
        fh = open(p, "rb")  # noqa: SIM115 - closed by the with below, once the open's own errors are named
    except FileNotFoundError as err:
        raise MapFormatError(f"{p}: no such {what}") from err
    except IsADirectoryError as err:
        raise MapFormatError(f"{p}: is a folder, not a {what}") from err
    except PermissionError as err:
        raise MapFormatError(f"{p}: cannot read the {what} (permission denied)") from err
    except OSError as err:
        raise MapFormatError(f"{p}: cannot read the {what} ({err.strerror})") from err
    with fh:
        try:
            # numpy takes anything that is not a zip archive for a pickle, and says so: not the news a reader needs.
            if not zipfile.is_zipfile(fh):
                raise MapFormatError(f"{p}: not a readable {what} (not an .npz archive)")
            fh.seek(0)
            with zipfile.ZipFile(fh) as zf:
                names = sorted(n.removesuffix(".npy") for n in zf.namelist() if n.endswith(".npy"))
                arrays = {n: _npz_member(p, what, zf, n, want) for n, want in members.items() if n in names}
                return arrays, names
        except MapFormatError:
            raise
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError, NotImplementedError,
                RuntimeError) as err:  # fmt: skip
            # zipfile raises NotImplementedError for an unknown compression, RuntimeError for an encrypted member.
            why = " ".join(str(err).split())
            raise MapFormatError(f"{p}: truncated or corrupt {what} ({type(err).__name__}: {why})") from err
