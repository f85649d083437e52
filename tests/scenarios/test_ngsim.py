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
