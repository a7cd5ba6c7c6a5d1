"""Measured alignments on disk: ``.csv``/``.npz`` files to a :class:`~.track.Track` and back.

File format (both kinds): the samples ``distance_m`` [m] and ``alignment_m`` [m] (SI, not mm). CSV:
header ``distance_m,alignment_m``, one sample per line. NPZ: two 1-D arrays of those names. Reading
checks the file and hands the samples to :func:`railjax.model.track.track_from_samples`, which
resamples them onto the uniform grid; writing stores a track's nodes with 17 significant digits.
Every error is a one-line :class:`railjax.model.spectrum.TrackError` naming the file.

Example:
    >>> import railjax; _ = railjax.configure()
    >>> import tempfile, pathlib
    >>> import jax.numpy as jnp
    >>> from railjax.model.track import Track
    >>> tr = Track(jnp.array([0.0, 1e-3, 0.0, -1e-3, 0.0]), jnp.zeros(5), jnp.asarray(0.5))
    >>> path = save_alignment(pathlib.Path(tempfile.mkdtemp()) / "t.csv", tr)
    >>> path.read_text().splitlines()[:2]
    ['distance_m,alignment_m', '0,0']
    >>> [float(v) for v in load_alignment(path, dx_m=0.5).values]
    [0.0, 0.001, 0.0, -0.001, 0.0]
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from railjax.common import resources
from railjax.common.safeio import atomic_path
from railjax.model.spectrum import TrackError
from railjax.model.track import Track, check_plausible_alignment, track_from_samples

CSV_HEADER = ("distance_m", "alignment_m")
"""Column names of a CSV file and array names of an NPZ file."""
CSV_BYTES_PER_FILE_BYTE = 10
"""Python's rows of a CSV file take about this many bytes per byte of file."""
NPZ_BYTES_PER_FILE_BYTE = 3
"""Reading an .npz file takes about this many bytes per byte of file (arrays and copies)."""


def _check_size(path: Path, per_byte: float) -> None:
    """Refuse, before reading, a file whose rows would not fit in the memory limit."""
    resources.check(
        resources.file_estimate(path, what=f"reading {path}", bytes_per_byte=per_byte),
        "use a smaller file (or one resampled to a coarser grid)",
    )


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise TrackError(f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise TrackError(f"{path} is not a text CSV file") from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise TrackError(f"{path} is empty; expected header {','.join(CSV_HEADER)}")
    header = tuple(c.strip() for c in rows[0])
    if header != CSV_HEADER:
        raise TrackError(
            f"{path}: header must be {','.join(CSV_HEADER)}, got {','.join(header) or '(empty)'}"
        )
    data = []
    for lineno, row in enumerate(rows[1:], start=2):
        if len(row) != 2:
            raise TrackError(f"{path} line {lineno}: expected 2 columns, got {len(row)}")
        try:
            data.append((float(row[0]), float(row[1])))
        except ValueError:
            raise TrackError(
                f"{path} line {lineno}: non-numeric value in {','.join(row)!r}"
            ) from None
    arr = np.asarray(data, dtype=float).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]


def _read_npz(path: Path) -> tuple[np.ndarray, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in CSV_HEADER if k not in z.files]
            if missing:
                raise TrackError(f"{path}: missing array(s) {', '.join(missing)}")
            d, a = np.asarray(z[CSV_HEADER[0]]), np.asarray(z[CSV_HEADER[1]])
    except TrackError:
        raise
    except (OSError, ValueError) as exc:
        raise TrackError(f"cannot read {path} as .npz: {exc}") from None
    if d.ndim != 1 or a.shape != d.shape:
        raise TrackError(f"{path}: distance_m and alignment_m must be 1-D arrays of equal length")
    if not (np.issubdtype(d.dtype, np.number) and np.issubdtype(a.dtype, np.number)):
        raise TrackError(f"{path}: distance_m and alignment_m must be numeric")
    return d.astype(float), a.astype(float)


def load_alignment(path, *, dx_m: float, taper_m: float = 0.0) -> Track:
    """Load a measured alignment from ``.csv`` or ``.npz`` and resample it (see below).

    CSV: header ``distance_m,alignment_m``, one sample per line, SI units. NPZ: arrays
    ``distance_m`` and ``alignment_m``. Resampling as in
    :func:`railjax.model.track.track_from_samples`.

    Raises:
        TrackError: unreadable file, wrong header or extension, non-numeric or invalid data.
        railjax.common.errors.ResourceError: the file's rows or the resampled grid would not fit in
            the memory limit (:mod:`railjax.common.resources`), checked before each is built.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        _check_size(path, CSV_BYTES_PER_FILE_BYTE)
        d, a = _read_csv(path)
    elif suffix == ".npz":
        _check_size(path, NPZ_BYTES_PER_FILE_BYTE)
        d, a = _read_npz(path)
    else:
        raise TrackError(f"alignment file must end in .csv or .npz, got {path.name!r}")
    return track_from_samples(d, a, dx_m=dx_m, taper_m=taper_m)


def load_alignment_csv(path, *, dx_m: float, taper_m: float = 0.0) -> Track:
    """Load a measured alignment CSV (header ``distance_m,alignment_m``, SI) as a :class:`Track`.

    Args:
        path: CSV file.
        dx_m: output grid step [m].
        taper_m: lead-in taper [m] applied after resampling, 0 for none.

    Raises:
        TrackError: see :func:`load_alignment`.
    """
    path = Path(path)
    _check_size(path, CSV_BYTES_PER_FILE_BYTE)
    d, a = _read_csv(path)
    return track_from_samples(d, a, dx_m=dx_m, taper_m=taper_m)


WRITE_HINT = (
    "track files hold metres, and reading one back (load_alignment, --from-csv) takes a larger "
    "value for millimetres"
)
"""Ends the message of a track too large to write (:func:`check_saveable`)."""


def check_saveable(track: Track) -> None:
    """Refuse a track that :func:`save_alignment` would write but :func:`load_alignment` refuse.

    One track (not a batch) whose values stay within the reader's plausible magnitude
    (:func:`railjax.model.track.check_plausible_alignment`, the rule the reader applies).

    Raises:
        TrackError: a batched track, or values beyond
            :data:`railjax.model.track.MAX_PLAUSIBLE_ALIGNMENT_M`.
    """
    values = np.asarray(track.values, dtype=float)
    if values.ndim != 1:
        raise TrackError(f"save_alignment takes one track, got values of shape {values.shape}")
    check_plausible_alignment(values, why=WRITE_HINT)


def save_alignment(path, track: Track) -> Path:
    """Write an unbatched track's nodes as ``.csv`` or ``.npz`` (``distance_m``, ``alignment_m``).

    Values are written with 17 significant digits, so reading back at the same ``dx`` reproduces
    the node values exactly (slopes are re-derived from a spline on reading).

    Raises:
        TrackError: other extension, a batched track, or one :func:`load_alignment` would refuse
            (:func:`check_saveable`).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".npz"):
        raise TrackError(f"output file must end in .csv or .npz, got {path.name!r}")
    check_saveable(track)
    values = np.asarray(track.values, dtype=float)
    x = np.arange(values.size) * float(np.asarray(track.dx))
    with atomic_path(path) as tmp:
        if suffix == ".csv":
            np.savetxt(
                tmp,
                np.column_stack([x, values]),
                delimiter=",",
                header=",".join(CSV_HEADER),
                comments="",
                fmt="%.17g",
            )
        else:
            with open(tmp, "wb") as fh:  # a file object: np.savez would append ".npz"
                np.savez(fh, **{CSV_HEADER[0]: x, CSV_HEADER[1]: values})
    return path
