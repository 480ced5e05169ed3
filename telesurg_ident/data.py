"""Recordings of one axis: loading, validation and derivative estimation.

A recording is a CSV with a header and the columns ``t`` (s, strictly increasing, regular),
``u`` (the actuator input: armature voltage, V), ``x`` (measured position, m) and
optionally ``ref`` (m, the reference the controller tracked); or an EMPS benchmark
``.mat`` file (``t``, ``qm``, ``vir``, ``qg``, ``gtau``, ``kp``, ``kv``; force =
``gtau * vir``). Every check runs before any fitting and fails with a
:class:`DataError` that names the column and the data row (1 = the first row after
the header).
"""

from __future__ import annotations

import csv
import re
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from telesurg_env.io import atomic_write_csv

__all__ = [
    "DataError",
    "Recording",
    "Undecidable",
    "check_plausible",
    "load_recording",
    "validate",
]

MIN_SAMPLES = 200
#: No column of a recording of a lead-screw axis in SI units comes near this: a cell
#: beyond it is a unit or export error (1e300, a sentinel, a timestamp in ns...).
ABSURD = 1e6
#: The slowest sample rate the windowed fit can use (Hz): its 50 ms windows need a few
#: samples each.
MIN_RATE_HZ = 50.0
SAMPLING_TOLERANCE = 0.05  # max |dt - median dt| / median dt


class DataError(ValueError):
    """A recording that cannot be used, or cannot decide a question."""


class Undecidable(DataError):
    """A recording that cannot decide any effect (the carriage hardly moves)."""


@dataclass(frozen=True)
class Recording:
    """One axis's recording.

    Attributes
    ----------
    t, u, x : ndarray
        Time (s), input (V) and measured position (m).
    ref : ndarray or None
        Reference tracked by the controller (m).
    force_gain : float
        Input-to-force-channel gain: 1 for a voltage-driven axis (the channel is the
        armature voltage), ``gtau`` (N/V) for EMPS (the channel is the force).
    controller : dict or None
        The loop that produced it, for closed-loop re-simulation:
        ``{"kind": "pi", "kp_v_m": .., "ki_v_m_s": .., ...}`` or
        ``{"kind": "emps", "kp": .., "kv": .., "saturation_v": 10}``.
    name : str
        Where it came from.
    """

    t: np.ndarray
    u: np.ndarray
    x: np.ndarray
    ref: np.ndarray | None = None
    force_gain: float = 1.0
    controller: dict[str, Any] | None = None
    name: str = "recording"
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # Lists or integer arrays as given in Python: float arrays, as a loaded file has.
        for col in ("t", "u", "x", "ref"):
            v = getattr(self, col)
            if v is not None and not (isinstance(v, np.ndarray) and v.dtype == np.float64):
                try:
                    object.__setattr__(self, col, np.asarray(v, dtype=np.float64))
                except (TypeError, ValueError) as err:
                    raise DataError(f"{self.name}: column '{col}' is not numbers ({err})") from None

    @property
    def dt(self) -> float:
        """Sampling period (s), the median step."""
        return float(np.median(np.diff(self.t)))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)

    @property
    def channel(self) -> np.ndarray:
        """The force/voltage channel: ``force_gain * u``."""
        return self.force_gain * self.u

    def segment(self, start: int, stop: int) -> Recording:
        """Samples ``start:stop`` (time kept as recorded)."""
        ref = None if self.ref is None else self.ref[start:stop]
        return replace(
            self, t=self.t[start:stop], u=self.u[start:stop], x=self.x[start:stop], ref=ref
        )

    def to_csv(self, path: str | Path) -> Path:
        """Write the recording as the CSV that :func:`load_recording` reads (columns
        ``t, u, x`` and ``ref`` when present; full precision; atomic)."""
        cols = [self.t, self.u, self.x] + ([] if self.ref is None else [self.ref])
        header = ["t", "u", "x"] + ([] if self.ref is None else ["ref"])
        rows = ([repr(float(v)) for v in row] for row in zip(*cols, strict=True))
        atomic_write_csv(Path(path), header, rows)
        return Path(path)

    def split(self, fit_fraction: float = 0.7) -> tuple[Recording, Recording]:
        """The first ``fit_fraction`` for fitting, the rest held out."""
        k = int(round(self.n * fit_fraction))
        return self.segment(0, k), self.segment(k, self.n)


def _validate(
    t: np.ndarray,
    u: np.ndarray,
    x: np.ndarray,
    ref: np.ndarray | None,
    name: str,
    *,
    require_motion: bool = True,
) -> None:
    cols = {"t": t, "u": u, "x": x}
    if ref is not None:
        cols["ref"] = ref
    shapes = {col: np.shape(v) for col, v in cols.items()}
    if any(len(sh) != 1 for sh in shapes.values()) or len(set(shapes.values())) > 1:
        raise DataError(
            f"{name}: the columns must be 1-D and of one length, got shapes "
            + ", ".join(f"{col} {sh}" for col, sh in shapes.items())
        )
    for col, v in cols.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise DataError(
                f"{name}: column '{col}' has a NaN or infinite value at data row "
                f"{int(bad[0]) + 1}: drop the row, or fill it from its neighbours"
            )
        big = np.flatnonzero(np.abs(v) > ABSURD)
        if big.size:
            # Time stamps from a clock (Unix seconds, 1.7e9 in 2024) are the usual cause
            # for t: the record's own time is what the fit needs. A t that starts near 0
            # and still grows that far is in a smaller unit (us, ns).
            if abs(float(t[0])) < 1e-3 * abs(float(v[big[0]])):
                hint = ": t in microseconds or nanoseconds? It must be in seconds"
            else:
                hint = ": clock time stamps? Give the time since the record's start, t - t[0]"
            raise DataError(
                f"{name}: column '{col}' is {v[big[0]]:.3g} at data row {int(big[0]) + 1}, "
                f"beyond any plausible value (|{col}| <= {ABSURD:g} in SI units)"
                + (hint if col == "t" else "")
            )
    if t.size < MIN_SAMPLES:
        raise DataError(f"{name}: too few samples ({t.size}); need at least {MIN_SAMPLES}")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        raise DataError(
            f"{name}: column 't' is not strictly increasing at data row {int(bad[0]) + 2} "
            f"({t[bad[0]]:g} then {t[bad[0] + 1]:g}): drop repeated samples and sort the "
            "rows by time"
        )
    med = float(np.median(dt))
    dev = np.abs(dt - med) / med
    bad = np.flatnonzero(dev > SAMPLING_TOLERANCE)
    if bad.size:
        raise DataError(
            f"{name}: column 't' is irregularly sampled at data row {int(bad[0]) + 2}: step "
            f"{dt[bad[0]]:g} s against a median of {med:g} s (tolerance {SAMPLING_TOLERANCE:.0%}); "
            "the model holds each u over its sample period, so resample the record onto a "
            "regular grid (u held from sample to sample, x and ref interpolated) or log at "
            "a fixed rate"
        )
    if require_motion and float(np.ptp(x)) <= 0:
        raise DataError(f"{name}: column 'x' never moves: the data cannot identify a plant")


def validate(rec: Recording) -> None:
    """The checks every loaded file gets (finite, plausible cells, enough samples, a
    strictly increasing and regular t), for a :class:`Recording` built in Python: a
    :class:`DataError` naming the column and the row. (An x that never moves is left to
    the fit, whose answer is that the data cannot decide anything.)"""
    _validate(
        np.asarray(rec.t, dtype=np.float64),
        np.asarray(rec.u, dtype=np.float64),
        np.asarray(rec.x, dtype=np.float64),
        None if rec.ref is None else np.asarray(rec.ref, dtype=np.float64),
        rec.name,
        require_motion=False,
    )


def check_plausible(rec: Recording, *, supply_v: float, travel_m: tuple[float, float]) -> list[str]:
    """Unit errors caught before any fitting: a :class:`DataError` for a recording no
    axis of this kind can have made, and the warnings (one line each) for one that is
    merely unusual. Units are SI: t in s, u in V, x in m."""
    where = rec.name
    fs = 1.0 / rec.dt
    # (A relative tolerance: exactly 50 Hz computed from float time stamps may come out
    # a hair under.)
    if fs < MIN_RATE_HZ * (1.0 - 1e-9):
        raise DataError(
            f"{where}: column 't' steps by {rec.dt:g} s ({fs:g} Hz); the fit needs at least "
            f"{MIN_RATE_HZ:g} Hz: is t in ms?"
        )
    u_max = float(np.max(np.abs(rec.u)))
    if u_max > 10 * supply_v:
        raise DataError(
            f"{where}: column 'u' reaches {u_max:g} V against a {supply_v:g} V supply: is u in "
            "mV (or a PWM count)?"
        )
    span = travel_m[1] - travel_m[0]
    x_span = float(np.ptp(rec.x))
    if x_span > 2 * span:
        raise DataError(
            f"{where}: column 'x' spans {x_span:g} m on a {span:g} m travel: is x in mm?"
        )
    x_lo, x_hi = float(np.min(rec.x)), float(np.max(rec.x))
    margin = 0.05 * span  # an encoder zeroed a little off the model's centre is fine
    if x_lo < travel_m[0] - margin or x_hi > travel_m[1] + margin:
        # The model's carriage cannot be where the record says: its end stops would hold
        # it there, and every window would read as no motion at all.
        raise DataError(
            f"{where}: column 'x' lies in [{x_lo:g}, {x_hi:g}] m, outside the axis's travel "
            f"[{travel_m[0]:g}, {travel_m[1]:g}] m between its end stops: is x zeroed "
            "elsewhere (shift it), in other units, or from another axis (the command line's "
            "--axis, the API's base_params)?"
        )
    warnings = []
    if rec.ref is not None:
        r_lo, r_hi = float(np.min(rec.ref)), float(np.max(rec.ref))
        if r_hi - r_lo > 2 * span:
            raise DataError(
                f"{where}: column 'ref' spans {r_hi - r_lo:g} m on a {span:g} m travel: is ref "
                "in mm?"
            )
        if r_lo < travel_m[0] - margin or r_hi > travel_m[1] + margin:
            warnings.append(
                f"column 'ref' reaches [{r_lo:.3g}, {r_hi:.3g}] m, beyond the axis's travel "
                f"[{travel_m[0]:g}, {travel_m[1]:g}] m: is it zeroed like x?"
            )
    if u_max > 1.05 * supply_v:
        warnings.append(
            f"column 'u' reaches {u_max:.3g} V, above the {supply_v:g} V supply: the driver "
            "saturates there, the fit takes the recorded value"
        )
    if fs < 100.0:
        warnings.append(
            f"{fs:g} Hz sampling: below 100 Hz a 50 ms window holds fewer than 5 samples"
        )
    return warnings


#: The unit each column must be in, when its header states one ("t [s]").
SI_UNITS = {"t": "s", "u": "v", "x": "m", "ref": "m"}


def _column_name(cell: str, where: str = "") -> str:
    """A header cell as a column name: trimmed, lower case, a trailing unit in brackets
    or parentheses dropped ("T", "t [s]", "u (V)"). A stated unit other than the SI one
    of a known column is a :class:`DataError` (the values are not converted)."""
    m = re.fullmatch(r"\s*(.*?)\s*[\[(]\s*([^\])]*?)\s*[\])]\s*", cell)
    name = (m.group(1) if m else cell.strip()).lower()
    unit = m.group(2).lower() if m else None
    if unit is not None and name in SI_UNITS and unit != SI_UNITS[name]:
        raise DataError(
            f"{where}: column {cell.strip()!r} is in {m.group(2)!r}; give {name} in "
            f"{SI_UNITS[name].replace('v', 'V')} (the values are read as such, not converted)"
        )
    return name


def load_csv(path: Path) -> Recording:
    """Read and validate a CSV recording (``t``, ``u``, ``x``, optional ``ref``), UTF-8
    with or without the byte-order mark that spreadsheets write ("CSV UTF-8")."""
    try:
        with path.open(newline="", encoding="utf-8-sig", errors="strict") as f:
            reader = csv.reader(f)
            try:
                # Column names as loggers write them too: "T", "t [s]", "u (V)".
                header = [_column_name(h, str(path)) for h in next(reader)]
            except StopIteration:
                raise DataError(f"{path}: empty file") from None
            missing = [c for c in ("t", "u", "x") if c not in header]
            if missing:
                # A semicolon or tab file reads as one column (a decimal comma with it).
                sep = next((c for c in (";", "\t") if len(header) == 1 and c in header[0]), None)
                hint = (
                    f": its separator is {'a tab' if sep == chr(9) else repr(sep)}, and the "
                    "columns must be separated by commas (decimal points, not commas)"
                    if sep
                    else ""
                )
                raise DataError(
                    f"{path}: missing column(s) {missing}; the header is {header} (a "
                    "comma-separated file whose first line names its columns: t,u,x[,ref])" + hint
                )
            twice = sorted({c for c in ("t", "u", "x", "ref") if header.count(c) > 1})
            if twice:
                raise DataError(f"{path}: column(s) {twice} named more than once in {header}")
            unused = [h for h in header if h not in ("t", "u", "x", "ref")]
            if unused:
                # A misspelt "ref" ("reference", "r") would otherwise vanish unseen.
                warnings.warn(
                    f"{path}: column(s) {unused} not used: the columns read are t, u, x "
                    "and ref (the reference, optional)",
                    UserWarning,
                    stacklevel=2,
                )
            idx = {c: header.index(c) for c in ("t", "u", "x", "ref") if c in header}
            data: dict[str, list[float]] = {c: [] for c in idx}
            for row_no, row in enumerate(reader, start=1):  # data rows, after the header
                if not row:
                    continue
                if len(row) != len(header):
                    raise DataError(
                        f"{path}: data row {row_no} has {len(row)} cells, the header {len(header)}"
                    )
                for col, i in idx.items():
                    try:
                        data[col].append(float(row[i]))
                    except (ValueError, IndexError):
                        cell = row[i] if i < len(row) else ""
                        # A row of units under the header (a logger's export) is the
                        # usual cause on the first row: units go in the header.
                        units = (
                            f" (a row of units under the header? Remove it; units may "
                            f"go in the header's names, e.g. '{col} [s]')"
                            if row_no == 1
                            else ""
                        )
                        raise DataError(
                            f"{path}: data row {row_no}, column '{col}': {cell!r} is not a "
                            f"number{units}"
                        ) from None
    except (UnicodeDecodeError, csv.Error) as err:
        # A binary or mis-encoded file: say so, with the file's name.
        raise DataError(f"{path}: not a text CSV file ({type(err).__name__}: {err})") from None
    arr = {c: np.asarray(v, dtype=np.float64) for c, v in data.items()}
    ref = arr.get("ref")
    _validate(arr["t"], arr["u"], arr["x"], ref, str(path))
    return Recording(arr["t"], arr["u"], arr["x"], ref, name=str(path))


def load_emps(path: Path) -> Recording:
    """Read an EMPS benchmark ``.mat`` file (Janot, Gautier, Brunot, 2019)."""
    from scipy.io import loadmat

    try:
        d = loadmat(path)
    except Exception as err:  # scipy raises several types for a bad file
        raise DataError(f"{path}: not a readable MATLAB file ({err})") from None
    for key in ("t", "qm", "vir", "qg", "gtau", "kp", "kv"):
        if key not in d:
            raise DataError(f"{path}: not an EMPS file (variable '{key}' missing)")
    t, x, u, ref = (np.asarray(d[k], dtype=np.float64).ravel() for k in ("t", "qm", "vir", "qg"))
    _validate(t, u, x, ref, str(path))
    gtau = float(np.asarray(d["gtau"]).ravel()[0])
    ctrl = {
        "kind": "emps",
        "kp": float(np.asarray(d["kp"]).ravel()[0]),
        "kv": float(np.asarray(d["kv"]).ravel()[0]),
        "saturation_v": 10.0,
    }
    return Recording(
        t, u, x, ref, force_gain=gtau, controller=ctrl, name=path.name, meta={"emps": True}
    )


def load_recording(path: str | Path) -> Recording:
    """A recording from a CSV or an EMPS ``.mat`` file (recognised by its suffix)."""
    p = Path(path)
    if p.is_dir():
        raise DataError(f"{p}: is a folder, not a recording (a .csv or an EMPS .mat file)")
    if not p.is_file():
        raise DataError(f"{p}: no such file")
    if p.suffix.lower() == ".mat":
        return load_emps(p)
    return load_csv(p)
