"""The NGSIM reader on fixtures written here, in all three public layouts, malformed included."""

import numpy as np
import pytest

from platoonlc.errors import DataError
from platoonlc.scenarios.ngsim import (
    COMBINED_EXTRA,
    DEFAULT_LENGTH,
    DEFAULT_WIDTH,
    FT,
    SITE_COLUMNS,
    read_ngsim,
)

#: (vehicle, frame, Local_Y [ft], length [ft], width [ft], v [ft/s], lane)
ROWS = [
    (1, 10, 100.0, 15.0, 6.0, 30.0, 2),
    (2, 10, 130.0, 0.0, 0.0, 33.0, 2),
    (3, 10, 120.0, 14.0, 6.5, 20.0, 3),
    (1, 11, 103.0, 15.0, 6.0, 30.0, 2),
    (2, 11, 133.3, 0.0, 0.0, 33.0, 2),
]


def site_row(vid, frame, y, length, width, v, lane):
    row = dict.fromkeys(SITE_COLUMNS, 0)
    row.update(Vehicle_ID=vid, Frame_ID=frame, Local_Y=y, v_Length=length, v_Width=width,
               v_Vel=v, Lane_ID=lane, Local_X=12.0, v_Class=2)
    return row


def write_site_csv(path, rows=ROWS):
    lines = [",".join(SITE_COLUMNS)]
    lines += [",".join(str(site_row(*r)[c]) for c in SITE_COLUMNS) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_text(path, rows=ROWS):
    lines = ["  ".join(str(site_row(*r)[c]) for c in SITE_COLUMNS) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


COMBINED_COLUMNS = (list(SITE_COLUMNS[:14]) + list(COMBINED_EXTRA[:-1])
                    + list(SITE_COLUMNS[14:]) + ["Location"])


def write_combined(path, rows_by_location):
    # The public file spells one column "v_length"; the reader matches names case-blind.
    header = [("v_length" if c == "v_Length" else c) for c in COMBINED_COLUMNS]
    lines = [",".join(header)]
    for loc, rows in rows_by_location.items():
        for r in rows:
            row = site_row(*r)
            row.update(dict.fromkeys(COMBINED_EXTRA[:-1], 0), Location=loc)
            lines.append(",".join(str(row[c]) for c in COMBINED_COLUMNS))
    path.write_text("\n".join(lines) + "\n")
    return path


def check_values(traj):
    t = traj.table
    assert len(t) == len(ROWS)
    first = t[(t.vehicle == 1) & (t.frame == 10)].iloc[0]
    assert first.s == pytest.approx(100.0 * FT - 0.5 * 15.0 * FT)  # front bumper -> centre
    assert first.v == pytest.approx(30.0 * FT, rel=1e-6)
    assert first.length == pytest.approx(15.0 * FT, rel=1e-6)
    second = t[(t.vehicle == 2) & (t.frame == 10)].iloc[0]
    assert second.length == pytest.approx(DEFAULT_LENGTH)
    assert second.width == pytest.approx(DEFAULT_WIDTH)
    assert second.s == pytest.approx(130.0 * FT - 0.5 * DEFAULT_LENGTH, rel=1e-6)
    assert traj.lanes == [2, 3]
    assert list(traj.frames) == [10, 11]


def test_site_csv_layout(tmp_path):
    traj = read_ngsim(write_site_csv(tmp_path / "site.csv"))
    assert traj.layout == "site_csv"
    check_values(traj)


def test_text_layout(tmp_path):
    traj = read_ngsim(write_text(tmp_path / "trajectories-0400-0415.txt"))
    assert traj.layout == "text"
    check_values(traj)


def test_combined_layout_picks_the_only_location(tmp_path):
    traj = read_ngsim(write_combined(tmp_path / "all.csv", {"i-80": ROWS}))
    assert traj.layout == "combined_csv" and traj.location == "i-80"
    check_values(traj)


def test_combined_layout_with_several_locations(tmp_path):
    path = write_combined(tmp_path / "all.csv", {"us-101": ROWS[:2], "i-80": ROWS})
    with pytest.raises(DataError, match=r"several locations present \(i-80, us-101\)"):
        read_ngsim(path)
    check_values(read_ngsim(path, location="i-80"))
    with pytest.raises(DataError, match="location 'peachtree' not present"):
        read_ngsim(path, location="peachtree")


def test_all_layouts_give_the_same_table(tmp_path):
    a = read_ngsim(write_site_csv(tmp_path / "a.csv")).table
    b = read_ngsim(write_text(tmp_path / "b.txt")).table
    c = read_ngsim(write_combined(tmp_path / "c.csv", {"i-80": ROWS})).table
    for other in (b, c):
        np.testing.assert_allclose(a.to_numpy(float), other.to_numpy(float), rtol=1e-6)


@pytest.mark.parametrize("make, message", [
    (lambda p: p.write_text(""), "empty file"),
    (lambda p: p.write_text("\n\n"), "empty file"),
    (lambda p: p.write_text(",".join(c for c in SITE_COLUMNS if c != "Local_Y") + "\n"),
     "missing column.*Local_Y"),
    (lambda p: p.write_text("1 2 3\n"), "expected a CSV header or 18"),
])
def test_malformed_files(tmp_path, make, message):
    path = tmp_path / "bad.csv"
    make(path)
    with pytest.raises(DataError, match=message) as err:
        read_ngsim(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_non_numeric_cell_names_line_and_column(tmp_path):
    path = write_site_csv(tmp_path / "bad.csv")
    lines = path.read_text().splitlines()
    cells = lines[3].split(",")
    cells[SITE_COLUMNS.index("v_Vel")] = "fast"
    lines[3] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"bad.csv:4: column v_Vel: non-numeric value 'fast'"):
        read_ngsim(path)


@pytest.mark.parametrize("cell", ["", "nan", "NaN"])
def test_an_empty_or_nan_cell_names_line_and_column(tmp_path, cell):
    path = write_site_csv(tmp_path / "gap.csv")
    lines = path.read_text().splitlines()
    cells = lines[2].split(",")
    cells[SITE_COLUMNS.index("Local_Y")] = cell
    lines[2] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"gap.csv:3: column Local_Y: empty cell \(or NaN\)$"):
        read_ngsim(path)


def test_duplicated_vehicle_frame_rows(tmp_path):
    path = write_site_csv(tmp_path / "dup.csv", ROWS + [ROWS[1]])
    with pytest.raises(DataError, match=r"dup.csv:7: duplicated row for vehicle 2 in frame "
                                        r"10 \(first at line 3\)"):
        read_ngsim(path)


@pytest.mark.parametrize("lane", [0, -1, 2.5])
def test_lanes_that_do_not_exist(tmp_path, lane):
    rows = list(ROWS)
    rows[2] = rows[2][:6] + (lane,)
    path = write_site_csv(tmp_path / "lane.csv", rows)
    with pytest.raises(DataError, match=r"lane.csv:4: column Lane_ID: lane .* does not exist"):
        read_ngsim(path)


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match="cannot read"):
        read_ngsim(tmp_path / "nope.csv")


def _variant(path, transform):
    """The site CSV fixture, each line passed through ``transform`` (as bytes)."""
    good = write_site_csv(path.with_suffix(".good")).read_bytes()
    path.write_bytes(transform(good))
    return path


@pytest.mark.parametrize("name, transform", [
    ("bom", lambda b: b"\xef\xbb\xbf" + b),
    ("trailing-comma", lambda b: b.replace(b"\n", b",\n")),
    ("spreadsheet", lambda b: b.replace(b"\n", b",,\n")),
    ("crlf", lambda b: b.replace(b"\n", b"\r\n")),
    ("tsv", lambda b: b.replace(b",", b"\t")),
    ("blank-lines", lambda b: b"\n\n" + b.replace(b"\n", b"\n\n", 2)),
    ("latin-1-unused", lambda b: b.replace(b"Time_Headway", b"Time_Headway,Note").replace(
        b"\n1,", b",caf\xe9\n1,")),
    ("unused-twice", lambda b: b.replace(b"Time_Headway", b"Global_X")),
])
def test_valid_files_in_unusual_dress_read_like_the_plain_one(tmp_path, name, transform):
    plain = read_ngsim(write_site_csv(tmp_path / "plain.csv")).table
    got = read_ngsim(_variant(tmp_path / f"{name}.csv", transform)).table
    np.testing.assert_allclose(plain.to_numpy(float), got.to_numpy(float), rtol=1e-6)


def test_line_numbers_count_blank_lines(tmp_path):
    # header, blank, row 1, blank, row 2, row 3 (vehicle 3, 20 ft/s): line 6 of the file
    path = _variant(tmp_path / "blank.csv", lambda b: b.replace(b"\n", b"\n\n", 2)
                    .replace(b",20.0,", b",fast,"))
    with pytest.raises(DataError, match=r"blank.csv:6: column v_Vel: non-numeric value"):
        read_ngsim(path)


def test_a_pipe_reads_like_the_file(tmp_path):
    import gzip
    import os
    import threading

    plain = read_ngsim(write_site_csv(tmp_path / "plain.csv")).table
    for payload in ((tmp_path / "plain.csv").read_bytes(),
                    gzip.compress((tmp_path / "plain.csv").read_bytes())):
        fifo = tmp_path / "fifo"
        fifo.unlink(missing_ok=True)
        os.mkfifo(fifo)
        writer = threading.Thread(target=fifo.write_bytes, args=(payload,), daemon=True)
        writer.start()
        got: list = []
        reader = threading.Thread(target=lambda out, f: out.append(read_ngsim(f).table),
                                  args=(got, fifo), daemon=True)
        reader.start()
        reader.join(timeout=30)  # a reader that opens the pipe twice waits for ever
        assert got, "the pipe was not read (opened twice?)"
        got = got[0]
        np.testing.assert_allclose(plain.to_numpy(float), got.to_numpy(float), rtol=1e-6)


def _cut_gzip(path):
    import gzip

    blob = gzip.compress(b"".join(write_site_csv(path.with_suffix(".csv")).read_bytes()
                                  for _ in range(1)) * 200)
    path.write_bytes(blob[: len(blob) // 2])


@pytest.mark.parametrize("make, message", [
    (_cut_gzip, "the gzip file is cut off"),
    (lambda p: _variant(p, lambda b: b.replace(b"\n1,11,", b"," + b"9" * 40_000 + b"\n1,11,")),
     r":4: a line longer than 4096 bytes"),
    (lambda p: _variant(p, lambda b: b"x" * 5_000_000), r":1: a line longer than 4096 bytes"),
    (lambda p: _variant(p, lambda b: b.replace(b"\n2,11,", b"\n99999999999999999999,11,")),
     r":6: column Vehicle_ID: 1e\+20 is not an integer from 0 to 2147483647"),
    (lambda p: _variant(p, lambda b: b.replace(b"Time_Headway", b"Local_Y")),
     r":1: column Local_Y appears 2 times \(columns 6, 18\)"),
    (lambda p: _variant(p, lambda b: b"\x00\x01" + b), "not a text file"),
    (lambda p: _variant(p, lambda b: b.replace(b",30.0,", b",-inf,", 1)),
     r":2: column v_Vel: not a finite value: -inf"),
    (lambda p: _variant(p, lambda b: b.replace(b",2,0,0,0,0\n", b",0,0,0,0,0\n", 1)),
     r":2: column Lane_ID: lane 0 does not exist"),
])
def test_damaged_files_get_one_line_naming_the_problem(tmp_path, make, message):
    path = tmp_path / "bad.csv.gz"
    if make is not _cut_gzip:
        path = tmp_path / "bad.csv"
    make(path)
    with pytest.raises(DataError, match=message) as err:
        read_ngsim(path)
    text = str(err.value)
    assert "\n" not in text and "np." not in text and str(path) in text


def test_a_vehicle_that_jumps_is_refused_naming_it(tmp_path):
    rows = list(ROWS)
    rows[4] = (2, 11, 5133.3, 0.0, 0.0, 33.0, 2)  # 5000 ft in a tenth of a second
    with pytest.raises(DataError, match=r"jump.csv:6: vehicle 2 moves 1525.0 m between "
                                        r"frames 10 and 11 \(15250 m/s\)"):
        read_ngsim(write_site_csv(tmp_path / "jump.csv", rows))


def test_wrong_looking_data_is_named_in_a_warning(tmp_path):
    from platoonlc.errors import DataWarning

    # a vehicle on top of vehicle 1 in lane 2 at frame 10
    rows = [*ROWS, (4, 10, 101.0, 0.0, 0.0, 30.0, 2)]
    with pytest.warns(DataWarning, match=r"1 times two vehicles overlap.*vehicles 1 and 4 in "
                                         r"lane 2 at frame 10"):
        read_ngsim(write_site_csv(tmp_path / "overlap.csv", rows))
    # a file in metres without lengths: slow once read as feet
    slow = [(v, f, y * FT, 0.0, 0.0, sp * FT, lane) for v, f, y, _, _, sp, lane in ROWS]
    with pytest.warns(DataWarning, match="is the file in metres"):
        read_ngsim(write_site_csv(tmp_path / "metres.csv", slow))
    # the plain fixture warns of nothing
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_ngsim(write_site_csv(tmp_path / "plain.csv"))
