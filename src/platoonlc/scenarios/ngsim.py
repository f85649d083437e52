"""Reader of NGSIM vehicle-trajectory files, all three public layouts, detected automatically.

Layouts:

* ``site_csv``: the per-site CSV with a header row (``Vehicle_ID,Frame_ID,...,Time_Headway``);
* ``text``: the original whitespace-separated text file, 18 columns, no header;
* ``combined_csv``: the combined public CSV with the extra columns ``O_Zone, D_Zone, Int_ID,
  Section_ID, Direction, Movement, Location``; ``location`` picks the site.

Only the columns a scene needs are read (vehicle, frame, Local_Y, length, width, speed, lane),
in chunks, into compact numpy dtypes. Feet and ft/s become metres and m/s here and nowhere
else. ``Local_Y`` is the front bumper; the returned ``s`` is the vehicle centre. A length or
width of 0 (the camera-6 re-extraction fills neither) becomes :data:`DEFAULT_LENGTH` /
:data:`DEFAULT_WIDTH`.

Bad input raises :class:`~platoonlc.errors.DataError` with one line naming the file, the line
or column, and the problem.
"""

from __future__ import annotations

import gzip
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from platoonlc.errors import DataError

FT = 0.3048  #: metres per foot
#: Length of a vehicle whose recorded length is 0 [m]: the mean passenger-car length of the
#: I-80 data set is about 14.5 ft (4.4 m); 4.5 m is used.
DEFAULT_LENGTH = 4.5
#: Width of a vehicle whose recorded width is 0 [m] (about 6 ft).
DEFAULT_WIDTH = 1.9
#: Rows per chunk while reading (bounds the memory of the raw text being parsed; every
#: column of a row is parsed, so that a row with extra or missing fields is an error).
CHUNK_ROWS = 250_000
#: The first bytes of a gzip file.
GZIP_MAGIC = b"\x1f\x8b"
#: Below this median vehicle length [m] (after the feet-to-metres conversion) the file is
#: taken to be in metres already: the shortest cars are about 3.5 m (11.5 ft); a file in
#: metres converted as feet gives about 1.4 m for a 4.5-m car.
MIN_MEDIAN_LENGTH = 2.5

#: The 18 columns of the per-site layouts, in file order.
SITE_COLUMNS = ("Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "Local_X", "Local_Y",
                "Global_X", "Global_Y", "v_Length", "v_Width", "v_Class", "v_Vel", "v_Acc",
                "Lane_ID", "Preceding", "Following", "Space_Headway", "Time_Headway")
#: The columns only the combined public CSV has.
COMBINED_EXTRA = ("O_Zone", "D_Zone", "Int_ID", "Section_ID", "Direction", "Movement",
                  "Location")
#: Columns read, and the name each gets.
NEEDED = {"Vehicle_ID": "vehicle", "Frame_ID": "frame", "Local_Y": "y_front",
          "v_Length": "length", "v_Width": "width", "v_Vel": "v", "Lane_ID": "lane"}


@dataclass(frozen=True)
class Trajectories:
    """Vehicle states per frame, SI units.

    Attributes:
        path: the file read.
        layout: ``site_csv``, ``text`` or ``combined_csv``.
        location: the site (combined layout only), else None.
        table: one row per vehicle and frame, columns ``vehicle`` (int), ``frame`` (int),
            ``lane`` (int), ``s`` (centre position [m]), ``v`` [m/s], ``length`` [m],
            ``width`` [m]; sorted by frame, lane, s.
    """

    path: Path
    layout: str
    location: str | None
    table: pd.DataFrame

    @property
    def frames(self) -> np.ndarray:
        """The distinct frames, sorted."""
        return np.unique(self.table["frame"].to_numpy())

    @property
    def lanes(self) -> list[int]:
        """The distinct lane ids, sorted."""
        return sorted(int(x) for x in self.table["lane"].unique())


def _compression(path: Path) -> str | None:
    """``gzip`` if ``path`` is gzip-compressed (a ``.gz`` name must be), else None."""
    try:
        with path.open("rb") as fh:
            magic = fh.read(2)
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror})") from None
    if magic == GZIP_MAGIC:
        return "gzip"
    if path.suffix.lower() == ".gz":
        raise DataError(f"{path}: named .gz but not gzip-compressed")
    return None


def _first_line(path: Path) -> str:
    try:
        opener = gzip.open if _compression(path) == "gzip" else open
        with opener(path, "rt", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.strip():
                    return line
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    raise DataError(f"{path}: empty file")


def detect_layout(path: Path) -> tuple[str, list[str] | None]:
    """The layout of ``path`` and its header (None for the headerless text layout)."""
    line = _first_line(path).strip()
    if "," in line:
        header = [c.strip().strip('"') for c in line.split(",")]
        lower = {c.lower() for c in header}
        if not any(re.search(r"[a-z]", c) for c in lower):
            raise DataError(f"{path}:1: a CSV file needs a header row")
        missing = [c for c in NEEDED if c.lower() not in lower]
        if missing:
            raise DataError(f"{path}: missing column(s) {', '.join(missing)}")
        layout = "combined_csv" if "location" in lower else "site_csv"
        return layout, header
    fields = line.split()
    if len(fields) != len(SITE_COLUMNS):
        raise DataError(f"{path}:1: expected a CSV header or {len(SITE_COLUMNS)} "
                        f"whitespace-separated columns, found {len(fields)}")
    return "text", None


def _check_numeric(chunk: pd.DataFrame, path: Path, first_line: int) -> None:
    for col in chunk.columns:
        if col == "Location" or pd.api.types.is_numeric_dtype(chunk[col]):
            continue
        num = pd.to_numeric(chunk[col], errors="coerce")
        bad = np.flatnonzero(num.isna().to_numpy() & chunk[col].notna().to_numpy())
        i = int(bad[0]) if bad.size else int(np.flatnonzero(chunk[col].isna().to_numpy())[0])
        raise DataError(f"{path}:{first_line + i}: column {col}: non-numeric value "
                        f"{chunk[col].iloc[i]!r}")
    for col in chunk.columns:
        if col == "Location":
            continue
        nan = np.flatnonzero(chunk[col].isna().to_numpy())
        if nan.size:
            raise DataError(f"{path}:{first_line + int(nan[0])}: column {col}: empty cell")


def read_ngsim(path: str | Path, location: str | None = None) -> Trajectories:
    """Read an NGSIM trajectory file of any public layout (see the module docstring).

    Args:
        path: the file.
        location: the site to keep in the combined layout (e.g. ``i-80``); default: the only
            one present.

    Raises:
        DataError: unreadable or malformed file, unknown location, duplicated rows, lane ids
            that do not exist (not positive integers).
    """
    path = Path(path)
    layout, header = detect_layout(path)
    if location is not None and layout != "combined_csv":
        raise DataError(f"{path}: --location picks a site of the combined CSV layout; this "
                        f"is a one-site file ({layout})")
    compression = _compression(path)
    # Every column is parsed (no usecols): pandas then rejects a row with more or fewer
    # fields than the header, which usecols would let through silently.
    if layout == "text":
        names = list(SITE_COLUMNS)
        wanted = list(NEEDED)
        reader = pd.read_csv(path, sep=r"\s+", header=None, names=names,
                             chunksize=CHUNK_ROWS, engine="c", compression=compression)
        header_lines = 0
    else:
        canon = {c.lower(): c for c in NEEDED}
        canon["location"] = "Location"
        names = [canon.get(c.lower(), c) for c in header]
        wanted = list(NEEDED) + (["Location"] if layout == "combined_csv" else [])
        reader = pd.read_csv(path, header=0, names=names, chunksize=CHUNK_ROWS, engine="c",
                             skipinitialspace=True, compression=compression,
                             dtype={"Location": str} if layout == "combined_csv" else None,
                             low_memory=False)
        header_lines = 1
    parts = []
    locations: set[str] = set()
    line0 = header_lines + 1
    try:
        for chunk in reader:
            if chunk.empty:
                continue
            chunk = chunk[wanted]
            _check_numeric(chunk, path, line0)
            lines = np.arange(line0, line0 + len(chunk), dtype=np.int64)
            line0 += len(chunk)
            if layout == "combined_csv":
                loc = chunk["Location"].astype(str).str.strip()
                locations.update(loc.unique())
                if location is not None:
                    keep = (loc.str.lower() == location.lower()).to_numpy()
                    chunk, lines = chunk[keep], lines[keep]
            parts.append(_compact(chunk, lines))
    except pd.errors.ParserError as exc:
        raise DataError(f"{path}: cannot parse ({' '.join(str(exc).split())})") from None
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a text file") from None
    except (OSError, EOFError) as exc:  # e.g. a truncated gzip file
        raise DataError(f"{path}: cannot read ({exc})") from None
    raw = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
    if raw.empty and layout != "combined_csv":
        raise DataError(f"{path}: no data rows")
    loc_name = None
    if layout == "combined_csv":
        present = sorted(locations)
        if location is None:
            if len(present) != 1:
                raise DataError(f"{path}: several locations present ({', '.join(present)}); "
                                f"pick one with --location")
            loc_name = present[0]
        else:
            if not any(p.lower() == location.lower() for p in present):
                raise DataError(f"{path}: location {location!r} not present "
                                f"(present: {', '.join(present)})")
            loc_name = location
        if raw.empty:
            raise DataError(f"{path}: no data rows for location {loc_name!r}")
    return Trajectories(path=path, layout=layout, location=loc_name,
                        table=_finish(raw, path))


def _compact(chunk: pd.DataFrame, lines: np.ndarray) -> pd.DataFrame:
    out = pd.DataFrame({
        "vehicle": chunk["Vehicle_ID"].to_numpy(np.float64),
        "frame": chunk["Frame_ID"].to_numpy(np.float64),
        "lane": chunk["Lane_ID"].to_numpy(np.float64),
        "y_front": chunk["Local_Y"].to_numpy(np.float64) * FT,
        "v": (chunk["v_Vel"].to_numpy(np.float64) * FT).astype(np.float32),
        "length": (chunk["v_Length"].to_numpy(np.float64) * FT).astype(np.float32),
        "width": (chunk["v_Width"].to_numpy(np.float64) * FT).astype(np.float32),
        "line": lines,
    })
    return out


def _finish(raw: pd.DataFrame, path: Path) -> pd.DataFrame:
    for col in ("vehicle", "frame"):
        x = raw[col].to_numpy()
        bad = np.flatnonzero((x != np.round(x)) | (x < 0))
        if bad.size:
            i = int(bad[0])
            raise DataError(f"{path}:{raw['line'].iat[i]}: column "
                            f"{'Vehicle_ID' if col == 'vehicle' else 'Frame_ID'}: "
                            f"{x[i]!r} is not a non-negative integer")
    lane = raw["lane"].to_numpy()
    bad = np.flatnonzero((lane != np.round(lane)) | (lane < 1))
    if bad.size:
        i = int(bad[0])
        raise DataError(f"{path}:{raw['line'].iat[i]}: column Lane_ID: lane {lane[i]!r} does "
                        f"not exist (lane ids are integers from 1)")
    y = raw["y_front"].to_numpy()
    bad = np.flatnonzero(~np.isfinite(y))
    if bad.size:
        i = int(bad[0])
        raise DataError(f"{path}:{raw['line'].iat[i]}: column Local_Y: {y[i] / FT!r} is not "
                        f"a finite position")
    for col, name in (("v", "v_Vel"), ("length", "v_Length"), ("width", "v_Width")):
        x = raw[col].to_numpy()
        bad = np.flatnonzero(~np.isfinite(x) | (x < 0))
        if bad.size:
            i = int(bad[0])
            raise DataError(f"{path}:{raw['line'].iat[i]}: column {name}: negative value "
                            f"{float(x[i]) / FT:g}")
    table = pd.DataFrame({
        "vehicle": raw["vehicle"].to_numpy().astype(np.int64),
        "frame": raw["frame"].to_numpy().astype(np.int64),
        "lane": lane.astype(np.int16),
    })
    length = raw["length"].to_numpy()
    width = raw["width"].to_numpy()
    recorded = length[length > 0]
    if recorded.size and float(np.median(recorded)) < MIN_MEDIAN_LENGTH:
        raise DataError(f"{path}: the median vehicle length is {np.median(recorded):.2f} m "
                        f"once read as feet; the file looks like it is in metres (NGSIM "
                        f"files are in feet)")
    length = np.where(length > 0, length, DEFAULT_LENGTH).astype(np.float32)
    width = np.where(width > 0, width, DEFAULT_WIDTH).astype(np.float32)
    table["s"] = raw["y_front"].to_numpy() - 0.5 * length
    table["v"] = raw["v"].to_numpy()
    table["length"] = length
    table["width"] = width
    dup = table.duplicated(["vehicle", "frame"], keep="first").to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        vid, frame = int(table["vehicle"].iat[i]), int(table["frame"].iat[i])
        first = raw["line"].to_numpy()[(table["vehicle"].to_numpy() == vid)
                                       & (table["frame"].to_numpy() == frame)][0]
        raise DataError(f"{path}:{raw['line'].iat[i]}: duplicated row for vehicle {vid} in "
                        f"frame {frame} (first at line {first})")
    return table.sort_values(["frame", "lane", "s"], kind="stable").reset_index(drop=True)
