"""Project files: round trips and one-line errors naming file, line and column."""

import numpy as np
import pytest

from jaxresect import io


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_targets_roundtrip_and_errors(tmp_path):
    p = tmp_path / "t.csv"
    io.write_targets(p, ["A", "B"], [[0, 0, 0], [1.5, -2, 0.25]])
    ids, X = io.read_targets(p)
    assert ids == ["A", "B"]
    np.testing.assert_allclose(X, [[0, 0, 0], [1.5, -2, 0.25]])
    bad = write(tmp_path, "t1.csv", "id,X,Y\nA,0,0\n")
    with pytest.raises(ValueError, match=r"t1\.csv, line 1: missing column\(s\) Z"):
        io.read_targets(bad)
    bad = write(tmp_path, "t2.csv", "id,X,Y,Z\nA,0,0,0\nB,1,abc,0\n")
    with pytest.raises(ValueError, match=r"t2\.csv, line 3, column 'Y': 'abc' is not a number"):
        io.read_targets(bad)
    bad = write(tmp_path, "t3.csv", "id,X,Y,Z\nA,0,0,0\nA,1,1,0\n")
    with pytest.raises(ValueError, match=r"line 3, column 'id': duplicate target id 'A'"):
        io.read_targets(bad)
    bad = write(tmp_path, "t4.csv", "")
    with pytest.raises(ValueError, match="empty targets file"):
        io.read_targets(bad)
    with pytest.raises(ValueError, match="not found"):
        io.read_targets(tmp_path / "missing.csv")


def test_target_sigmas_roundtrip_and_errors(tmp_path):
    p = tmp_path / "t.csv"
    assert io.read_surveyed_targets(io.write_targets(p, ["A"], [[0, 0, 0]]))[2] is None
    io.write_targets(p, ["A", "B"], [[0, 0, 0], [1, 2, 3]],
                     sigmas=[[0.001, 0.002, 0.003], [0, 0, 0.0005]])
    ids, X = io.read_targets(p)
    assert ids == ["A", "B"]
    np.testing.assert_allclose(io.read_surveyed_targets(p)[2],
                               [[0.001, 0.002, 0.003], [0, 0, 5e-4]])
    for name, text, msg in (
            ("s1.csv", "id,X,Y,Z,sX,sZ\nA,0,0,0,1,1\n", r"s1\.csv: column\(s\) sX, sZ without sY"),
            ("s2.csv", "id,X,Y,Z,sX,sY,sZ\nA,0,0,0,0.1,-0.1,0\n",
             r"s2\.csv, line 2, column 'sY': '-0.1' is negative"),
            ("s3.csv", "id,X,Y,Z,sX,sY,sZ\nA,0,0,0,0.1,,0\n", r"line 2, column 'sY': empty"),
            ("s4.csv", "id,X,Y,Z,sX,sY,sZ\nA,0,0,0,0.1,x,0\n",
             r"column 'sY': 'x' is not a number")):
        with pytest.raises(ValueError, match=msg):
            io.read_surveyed_targets(write(tmp_path, name, text))


def test_observations_dense_arrays_and_errors(tmp_path):
    p = write(tmp_path, "o.csv", "frame,id,x,y,time,quality\n3,B,10,20,0.1,0.9\n3,A,1,2,0.1,0.8\n"
              "5,A,3,4,0.17,1\n")
    obs = io.read_observations(p, ids=["A", "B", "C"])
    assert list(obs.frames) == [3, 4, 5]
    assert obs.xy.shape == (3, 3, 2)
    np.testing.assert_allclose(obs.xy[0, 0], [1, 2])
    np.testing.assert_allclose(obs.xy[0, 1], [10, 20])
    assert np.isnan(obs.xy[1]).all() and np.isnan(obs.xy[:, 2]).all()
    assert obs.time[0] == pytest.approx(0.1) and np.isnan(obs.time[1])
    assert obs.extra["quality"][0, 1] == pytest.approx(0.9)
    out = tmp_path / "o2.csv"
    io.write_observations(out, obs.frames, obs.ids, obs.xy, time=obs.time)
    back = io.read_observations(out, ids=obs.ids)
    np.testing.assert_allclose(back.xy, obs.xy)
    bad = write(tmp_path, "o3.csv", "frame,id,x,y\n0,A,1,2\n0,Z,1,2\n")
    with pytest.raises(ValueError, match=r"o3\.csv, line 3, column 'id': unknown target id 'Z' "
                                         r"\(not in targets\.csv\)"):
        io.read_observations(bad, ids=["A"], targets_path="targets.csv")
    bad = write(tmp_path, "o4.csv", "frame,id,x,y\n0,A,1,2\n0,A,1,2\n")
    with pytest.raises(ValueError, match="line 3: duplicate observation of target 'A' in frame 0"):
        io.read_observations(bad)
    bad = write(tmp_path, "o5.csv", "frame,id,x,y\n0.5,A,1,2\n")
    with pytest.raises(ValueError, match=r"line 2, column 'frame': '0\.5' is not an integer"):
        io.read_observations(bad)
    bad = write(tmp_path, "o6.csv", "frame,id,x,y\n0,A,1\n")
    with pytest.raises(ValueError, match="line 2: 3 fields, expected 4"):
        io.read_observations(bad)


def test_table_blanks_invalid_rows_and_is_atomic(tmp_path):
    p = tmp_path / "m.csv"
    cols = {"frame": np.array([0, 1]), "time": np.array([0.0, 0.033]),
            "status": np.array([0, 1]), "rms_px": np.array([0.5, 9.0]),
            "surge": np.array([0.001, 5.0]), "n_points": np.array([12, 2])}
    io.write_table(p, cols)
    lines = p.read_text().splitlines()
    assert lines[0] == "frame,time,status,rms_px,surge,n_points"
    assert lines[2] == "1,0.033,1,,,2"
    back = io.read_table(p)
    assert np.isnan(back["surge"][1]) and back["surge"][0] == pytest.approx(0.001)
    assert not list(tmp_path.glob(".m.csv*"))  # no temporary file left behind
