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

The file may be gzip-compressed or a pipe (``--data <(zcat f.gz)``); a CSV header may be
comma- or tab-separated, start with a byte-order mark, and carry unnamed or repeated columns
that are not read (a spreadsheet's trailing separators); rows may end in one separator more
than the header; blank lines are skipped and counted, so line numbers in messages are the
file's. Bad input raises :class:`~platoonlc.errors.DataError` with one line naming the file,
the line or column, and the problem: lines longer than :data:`MAX_LINE_BYTES` (checked over
the raw bytes before parsing), a binary or cut-off file, a needed column twice, ids beyond
:data:`MAX_ID`.
"""

from __future__ import annotations

import gzip
import io
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from platoonlc.errors import DataError, DataWarning

if TYPE_CHECKING:  # pandas is imported where a file is read: it costs 0.4 s to load
    import pandas as pd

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
#: The longest line accepted [bytes]: an NGSIM row is about 100-250 bytes; a longer line
#: is a damaged or foreign file, refused before the parser would try to hold it.
MAX_LINE_BYTES = 4096
#: Bytes per block of the line-length scan.
SCAN_BLOCK = 1 << 20
NEWLINE = ord("\n")
BOM = "\ufeff"
#: NGSIM's frame period [s] (10 frames per second).
FRAME_S = 0.1
#: The fastest a vehicle may move between two of its frames [m/s]: beyond it a row is
#: damaged (a position off by thousands of feet), not driven.
MAX_IMPLIED_SPEED = 70.0
#: When no length is recorded the unit check falls back on speeds: a highway file whose
#: 99th-percentile speed is below this once read as feet [m/s] (29 km/h) is probably in
#: metres (the I-80 camera-6 file: 20.4 m/s).
MIN_P99_SPEED = 8.0
#: The largest vehicle or frame id accepted (NGSIM ids are below 10^5; a larger one is a
#: damaged cell).
MAX_ID = 2**31 - 1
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
#: Read where present: the lateral position of the front centre (for replayed tracks,
#: :mod:`platoonlc.scenarios.recorded`); without it the table's ``x`` is NaN.
OPTIONAL = {"Local_X": "x"}


@dataclass(frozen=True)
class Trajectories:
    """Vehicle states per frame, SI units.

    Attributes:
        path: the file read.
        layout: ``site_csv``, ``text`` or ``combined_csv``.
        location: the site (combined layout only), else None.
        table: one row per vehicle and frame, columns ``vehicle`` (int), ``frame`` (int),
            ``lane`` (int), ``s`` (centre position [m]), ``v`` [m/s], ``length`` [m],
            ``width`` [m], ``x`` (lateral position across the road [m], growing towards
            the higher lane ids; NaN where the file has no Local_X or the cell is not
            finite); sorted by frame, lane, s.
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


@dataclass(frozen=True)
class _Source:
    """Where the bytes of an NGSIM file come from.

    A regular file is read from its path (twice: a scan, then the parse). Anything else (a
    FIFO, ``--data <(zcat f.gz)``) can be read only once, so it is read whole into ``data``
    and decompressed there.
    """

    path: Path
    compression: str | None
    data: bytes | None = None

    def binary(self):
        """A binary stream of the (decompressed) text."""
        if self.data is not None:
            return io.BytesIO(self.data)
        return gzip.open(self.path, "rb") if self.compression else self.path.open("rb")

    def for_pandas(self) -> tuple[object, str | None]:
        """What :func:`pandas.read_csv` reads, and its compression."""
        if self.data is not None:
            return io.BytesIO(self.data), None
        return self.path, self.compression


def _open(path: Path) -> _Source:
    """The source of ``path``: gzip-compressed or not (a ``.gz`` name must be), whole in
    memory if it is not a regular file."""
    try:
        regular = path.is_file()
        with path.open("rb") as fh:
            raw = fh.read(2) if regular else fh.read()
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    compression = "gzip" if raw[:2] == GZIP_MAGIC else None
    if compression is None and path.suffix.lower() == ".gz":
        raise DataError(f"{path}: named .gz but not gzip-compressed")
    if regular:
        return _Source(path, compression)
    if compression:
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise DataError(f"{path}: cannot read ({_gzip_problem(exc)})") from None
    return _Source(path, None, raw)


def _gzip_problem(exc: Exception) -> str:
    return ("the gzip file is cut off" if isinstance(exc, EOFError)
            else str(exc) or type(exc).__name__)


def _scan(src: _Source) -> tuple[str, int, str | None]:
    """The first non-blank line, the number of blank lines before it and the line after it
    (None if there is none), once every line of
    the file is checked to be at most :data:`MAX_LINE_BYTES` long and its first block to
    hold no NUL byte (a binary file). The check runs over the raw bytes in blocks, so a
    file of one endless line is refused before the parser would try to hold it."""
    line_no, run, first_block = 1, 0, True
    try:
        with src.binary() as fh:
            while block := fh.read(SCAN_BLOCK):
                buf = np.frombuffer(block, np.uint8)
                if first_block and (buf == 0).any():
                    raise DataError(f"{src.path}: not a text file (it holds NUL bytes)")
                first_block = False
                ends = np.flatnonzero(buf == NEWLINE)
                lengths = np.diff(ends, prepend=-1)
                if lengths.size:
                    lengths[0] += run
                    run = buf.size - 1 - int(ends[-1])
                else:
                    run += buf.size
                over = np.flatnonzero(lengths > MAX_LINE_BYTES + 1)
                if over.size or run > MAX_LINE_BYTES:
                    at = line_no + (int(over[0]) if over.size else ends.size)
                    raise DataError(f"{src.path}:{at}: a line longer than {MAX_LINE_BYTES} "
                                    f"bytes (an NGSIM row has about 200)")
                line_no += ends.size
        with src.binary() as fh:
            for i, raw in enumerate(fh):
                line = raw.decode("utf-8", "replace")
                if i == 0:
                    line = line.removeprefix(BOM)
                if line.strip():
                    after = next(fh, None)
                    return line, i, None if after is None else after.decode("utf-8", "replace")
    except (OSError, EOFError) as exc:
        raise DataError(f"{src.path}: cannot read ({_gzip_problem(exc)})") from None
    raise DataError(f"{src.path}: empty file")


@dataclass(frozen=True)
class _Layout:
    """How a file is laid out: ``name`` (``site_csv``, ``text`` or ``combined_csv``), the
    column ``sep``, the ``header`` (None for the headerless text layout), the number of
    blank lines before the first line (``skip``) and the line after the first (``after``,
    None if there is none)."""

    name: str
    sep: str
    header: list[str] | None
    skip: int
    after: str | None = None


def detect_layout(path: Path) -> tuple[str, list[str] | None]:
    """The layout of ``path`` and its header (None for the headerless text layout)."""
    layout = _detect(_open(Path(path)))
    return layout.name, layout.header


def _detect(src: _Source) -> _Layout:
    line, skip, after = _scan(src)
    line = line.strip()
    sep = "," if "," in line else "\t" if re.search(r"[A-Za-z]", line) and "\t" in line else None
    if sep is None:
        fields = line.split()
        if len(fields) != len(SITE_COLUMNS):
            what = ("a tab- or comma-separated header" if re.search(r"[A-Za-z]", line)
                    else f"{len(SITE_COLUMNS)} whitespace-separated columns")
            raise DataError(f"{src.path}:{skip + 1}: expected a CSV header or "
                            f"{len(SITE_COLUMNS)} whitespace-separated columns, found "
                            f"{len(fields)} fields (not {what})")
        return _Layout("text", r"\s+", None, skip, after)
    header = [c.strip().strip('"') for c in line.split(sep)]
    lower = [c.lower() for c in header]
    if not any(re.search(r"[a-z]", c) for c in lower):
        raise DataError(f"{src.path}:{skip + 1}: a CSV file needs a header row")
    missing = [c for c in NEEDED if c.lower() not in lower]
    if missing:
        raise DataError(f"{src.path}: missing column(s) {', '.join(missing)}")
    for c in [*NEEDED, "Location"]:
        at = [i + 1 for i, x in enumerate(lower) if x == c.lower()]
        if len(at) > 1:
            raise DataError(f"{src.path}:{skip + 1}: column {c} appears "
                            f"{len(at)} times (columns {', '.join(map(str, at))})")
    layout = "combined_csv" if "location" in lower else "site_csv"
    return _Layout(layout, sep, header, skip, after)


def _column_names(layout: _Layout) -> list[str]:
    """The names pandas gets for a CSV header: the needed columns spelt as in
    :data:`NEEDED`, every other one made unique (an unnamed column, as a spreadsheet's
    trailing separators leave, or a repeated one); and one more unnamed column when the
    rows end in a separator the header does not (a trailing comma on every row)."""
    canon = {c.lower(): c for c in (*NEEDED, *OPTIONAL)}
    canon["location"] = "Location"
    names, seen = [], set()
    for i, c in enumerate(layout.header or []):
        name = canon.get(c.lower(), c) or f"_unnamed_{i + 1}"
        while name in seen:
            name = f"{name}_{i + 1}"
        seen.add(name)
        names.append(name)
    row = layout.after
    if row is not None and row.rstrip("\r\n").endswith(layout.sep) and (
            len(row.split(layout.sep)) == len(names) + 1):
        names.append("_trailing_separator")
    return names


def _check_numeric(chunk: pd.DataFrame, path: Path, lines: np.ndarray) -> pd.DataFrame:
    """``chunk`` with every column but Location numeric, or a DataError naming the first
    cell that is not a number (pandas leaves a column of text, or of integers too large for
    int64, as objects)."""
    import pandas as pd

    for col in chunk.columns:
        if col == "Location" or pd.api.types.is_numeric_dtype(chunk[col]):
            continue
        num = pd.to_numeric(chunk[col], errors="coerce")
        bad = np.flatnonzero(num.isna().to_numpy() & chunk[col].notna().to_numpy())
        if bad.size:
            i = int(bad[0])
            raise DataError(f"{path}:{lines[i]}: column {col}: non-numeric value "
                            f"{chunk[col].iloc[i]!r}")
        chunk = chunk.assign(**{col: num.astype(np.float64)})
    for col in chunk.columns:
        if col == "Location":
            continue
        nan = np.flatnonzero(chunk[col].isna().to_numpy())
        if nan.size:
            raise DataError(f"{path}:{lines[int(nan[0])]}: column {col}: empty cell (or NaN)")
    return chunk


def read_ngsim(path: str | Path, location: str | None = None) -> Trajectories:
    """Read an NGSIM trajectory file of any public layout (see the module docstring).

    Args:
        path: the file (a regular file, or a pipe such as ``<(zcat f.csv.gz)``).
        location: the site to keep in the combined layout (e.g. ``i-80``); default: the only
            one present.

    Raises:
        DataError: unreadable or malformed file, unknown location, duplicated rows, lane ids
            that do not exist (not positive integers).
    """
    import pandas as pd

    path = Path(path)
    src = _open(path)
    layout = _detect(src)
    if location is not None and layout.name != "combined_csv":
        raise DataError(f"{path}: --location picks a site of the combined CSV layout; this "
                        f"is a one-site file ({layout.name})")
    data, compression = src.for_pandas()
    # Every column is parsed (no usecols): pandas then rejects a row with more fields than
    # the header, which usecols would let through silently. Blank lines are kept as rows of
    # NaN and dropped here, so that line numbers in messages are those of the file.
    common = dict(chunksize=CHUNK_ROWS, engine="c", compression=compression,
                  encoding="utf-8-sig", encoding_errors="replace", skip_blank_lines=False)
    try:
        if layout.name == "text":
            names = list(SITE_COLUMNS)
            wanted = list(NEEDED) + list(OPTIONAL)
            reader = pd.read_csv(data, sep=layout.sep, header=None, names=names, **common)
            line0 = 1
        else:
            names = _column_names(layout)
            wanted = list(NEEDED) + (["Location"] if layout.name == "combined_csv" else [])
            wanted += [c for c in OPTIONAL
                       if c.lower() in {h.lower() for h in layout.header or []}]
            reader = pd.read_csv(data, sep=layout.sep, header=0, names=names,
                                 skiprows=layout.skip, skipinitialspace=True,
                                 dtype={"Location": str} if layout.name == "combined_csv"
                                 else None, low_memory=False, **common)
            line0 = layout.skip + 2
        parts = []
        locations: set[str] = set()
        for chunk in reader:
            lines = np.arange(line0, line0 + len(chunk), dtype=np.int64)
            line0 += len(chunk)
            filled = ~chunk.isna().all(axis=1).to_numpy()
            chunk, lines = chunk[wanted][filled], lines[filled]
            if chunk.empty:
                continue
            chunk = _check_numeric(chunk, path, lines)
            if layout.name == "combined_csv":
                loc = chunk["Location"].astype(str).str.strip()
                locations.update(loc.unique())
                if location is not None:
                    keep = (loc.str.lower() == location.lower()).to_numpy()
                    chunk, lines = chunk[keep], lines[keep]
            parts.append(_compact(chunk, lines))
    except pd.errors.ParserError as exc:
        raise DataError(f"{path}: cannot parse ({' '.join(str(exc).split())})") from None
    except (OSError, EOFError) as exc:  # e.g. a truncated gzip file
        raise DataError(f"{path}: cannot read ({_gzip_problem(exc)})") from None
    raw = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
    if raw.empty and layout.name != "combined_csv":
        raise DataError(f"{path}: no data rows")
    loc_name = None
    if layout.name == "combined_csv":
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
    return Trajectories(path=path, layout=layout.name, location=loc_name,
                        table=_finish(raw, path))


def _compact(chunk: pd.DataFrame, lines: np.ndarray) -> pd.DataFrame:
    import pandas as pd

    out = pd.DataFrame({
        "vehicle": chunk["Vehicle_ID"].to_numpy(np.float64),
        "frame": chunk["Frame_ID"].to_numpy(np.float64),
        "lane": chunk["Lane_ID"].to_numpy(np.float64),
        "y_front": chunk["Local_Y"].to_numpy(np.float64) * FT,
        "v": (chunk["v_Vel"].to_numpy(np.float64) * FT).astype(np.float32),
        "length": (chunk["v_Length"].to_numpy(np.float64) * FT).astype(np.float32),
        "width": (chunk["v_Width"].to_numpy(np.float64) * FT).astype(np.float32),
        "x": ((chunk["Local_X"].to_numpy(np.float64) * FT).astype(np.float32)
              if "Local_X" in chunk else np.full(len(chunk), np.nan, np.float32)),
        "line": lines,
    })
    return out


def _finish(raw: pd.DataFrame, path: Path) -> pd.DataFrame:
    import pandas as pd

    for col in ("vehicle", "frame"):
        x = raw[col].to_numpy()
        bad = np.flatnonzero((x != np.round(x)) | (x < 0) | (x > MAX_ID))
        if bad.size:
            i = int(bad[0])
            raise DataError(f"{path}:{raw['line'].iat[i]}: column "
                            f"{'Vehicle_ID' if col == 'vehicle' else 'Frame_ID'}: "
                            f"{float(x[i]):.15g} is not an integer from 0 to {MAX_ID}")
    lane = raw["lane"].to_numpy()
    bad = np.flatnonzero((lane != np.round(lane)) | (lane < 1))
    if bad.size:
        i = int(bad[0])
        raise DataError(f"{path}:{raw['line'].iat[i]}: column Lane_ID: lane "
                        f"{float(lane[i]):g} does not exist (lane ids are integers from 1)")
    y = raw["y_front"].to_numpy()
    bad = np.flatnonzero(~np.isfinite(y))
    if bad.size:
        i = int(bad[0])
        raise DataError(f"{path}:{raw['line'].iat[i]}: column Local_Y: {float(y[i]) / FT:g} is "
                        f"not a finite position")
    for col, name in (("v", "v_Vel"), ("length", "v_Length"), ("width", "v_Width")):
        x = raw[col].to_numpy()
        bad = np.flatnonzero(~np.isfinite(x) | (x < 0))
        if bad.size:
            i = int(bad[0])
            what = "negative value" if np.isfinite(x[i]) else "not a finite value:"
            raise DataError(f"{path}:{raw['line'].iat[i]}: column {name}: {what} "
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
    x = raw["x"].to_numpy() if "x" in raw else np.full(len(raw), np.nan, np.float32)
    table["x"] = np.where(np.isfinite(x), x, np.nan).astype(np.float32)
    dup = table.duplicated(["vehicle", "frame"], keep="first").to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        vid, frame = int(table["vehicle"].iat[i]), int(table["frame"].iat[i])
        first = raw["line"].to_numpy()[(table["vehicle"].to_numpy() == vid)
                                       & (table["frame"].to_numpy() == frame)][0]
        raise DataError(f"{path}:{raw['line'].iat[i]}: duplicated row for vehicle {vid} in "
                        f"frame {frame} (first at line {first})")
    _check_motion(table, raw["line"].to_numpy(), path)
    if not recorded.size and table.size:
        p99 = float(np.percentile(table["v"].to_numpy(), 99))
        if p99 < MIN_P99_SPEED:
            warnings.warn(f"{path}: no vehicle length is recorded and the 99th-percentile "
                          f"speed is {p99:.1f} m/s once read as feet; is the file in metres? "
                          f"(NGSIM files are in feet)", DataWarning, stacklevel=3)
    table = table.sort_values(["frame", "lane", "s"], kind="stable").reset_index(drop=True)
    _warn_overlaps(table, path)
    return table


def _check_motion(table: pd.DataFrame, lines: np.ndarray, path: Path) -> None:
    """Refuse a vehicle that moves faster than :data:`MAX_IMPLIED_SPEED` between two of
    its frames (a damaged position), naming it, the frames and the line."""
    order = np.lexsort((table["frame"].to_numpy(), table["vehicle"].to_numpy()))
    veh = table["vehicle"].to_numpy()[order]
    frame = table["frame"].to_numpy()[order]
    s = table["s"].to_numpy()[order]
    same = veh[1:] == veh[:-1]
    frames = np.where(same, np.diff(frame), 1)  # > 0 within a vehicle (no duplicates)
    speed = np.abs(np.diff(s)) / (frames * FRAME_S)
    bad = np.flatnonzero(same & (speed > MAX_IMPLIED_SPEED))
    if bad.size:
        i = int(bad[0])
        raise DataError(f"{path}:{lines[order[i + 1]]}: vehicle {veh[i]} moves "
                        f"{abs(s[i + 1] - s[i]):.1f} m between frames {frame[i]} and "
                        f"{frame[i + 1]} ({speed[i]:.0f} m/s): a damaged position")


def _warn_overlaps(table: pd.DataFrame, path: Path) -> None:
    """Warn, naming the first, when two vehicles overlap in a lane in a frame (``table``
    sorted by frame, lane, s). Scenes with such a pair are not drawn (a scene refuses
    overlapping vehicles)."""
    frame, lane = table["frame"].to_numpy(), table["lane"].to_numpy()
    s, length = table["s"].to_numpy(), table["length"].to_numpy()
    same = (frame[1:] == frame[:-1]) & (lane[1:] == lane[:-1])
    gap = s[1:] - s[:-1] - 0.5 * (length[1:] + length[:-1])
    bad = np.flatnonzero(same & (gap < 0))
    if bad.size:
        i = int(bad[0])
        veh = table["vehicle"].to_numpy()
        warnings.warn(f"{path}: {bad.size} times two vehicles overlap in a lane (first: "
                      f"vehicles {veh[i]} and {veh[i + 1]} in lane {lane[i]} at frame "
                      f"{frame[i]}, by {-gap[i]:.2f} m); no scene is drawn where they do",
                      DataWarning, stacklevel=3)
