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


def test_simulator_and_design_records_roundtrip_and_errors(tmp_path):
    """hidden.csv, sigmas.csv and the JSON records read back what was written; a bad file
    gets one line naming the file, the line and the column."""
    p = io.write_hidden(tmp_path / "hidden.csv", [0, 3, 3], ["T1", "T2", "T7"],
                        ["occluded", "outside", "behind"])
    h = io.read_hidden(p)
    assert h.frames.tolist() == [0, 3, 3] and h.ids == ["T1", "T2", "T7"]
    assert h.reasons == ["occluded", "outside", "behind"]
    p.write_text("frame,id,reason\n0,T1,occluded\nx,T2,outside\n")
    with pytest.raises(ValueError, match=r"hidden.csv, line 3, column 'frame'"):
        io.read_hidden(p)
    rows = [{"layout": "given", "pose": k, "heave": 0.1 * k, "n_visible": 6,
             "sigma_heave": 1.234567890123e-4 * (k + 1)} for k in range(3)]
    rows[1]["sigma_heave"] = float("nan")
    rows[2]["heave"] = float("inf")                 # a singular pose's sigma: kept as inf
    p = io.write_sigmas(tmp_path / "sigmas.csv", rows)
    assert p.read_text().splitlines()[2:] == ["given,1,0.1,6,nan", "given,2,inf,6,0.000370370367"]
    s = io.read_sigmas(p)
    assert s["layout"] == ["given"] * 3 and s["pose"].tolist() == [0, 1, 2]
    np.testing.assert_allclose(s["sigma_heave"], [1.234567890e-4, np.nan, 3.703703670e-4],
                               rtol=1e-9)
    assert s["heave"][2] == np.inf
    (tmp_path / "sigmas.csv").write_text("layout,pose,sigma_heave\ngiven,0,abc\n")
    with pytest.raises(ValueError, match=r"sigmas.csv, line 2, column 'sigma_heave'"):
        io.read_sigmas(tmp_path / "sigmas.csv")
    summary = {"optimised": {"before": 1.5, "after": float("nan")}}
    assert io.read_design_summary(io.write_design_summary(tmp_path / "d.json", summary)) == \
        {"optimised": {"before": 1.5, "after": None}}
    assert io.read_scene(io.write_scene(tmp_path / "scene.json", {"fps": 30.0, "n_frames": 4}))\
        == {"fps": 30.0, "n_frames": 4}
    (tmp_path / "scene.json").write_text('{"fps": 30.0,\n "n_frames": }')
    with pytest.raises(ValueError, match=r"scene.json, line 2, column \d+: not JSON") as e:
        io.read_scene(tmp_path / "scene.json")
    assert "\n" not in str(e.value)
    (tmp_path / "scene.json").write_text('{"fps": 30.0}')
    with pytest.raises(ValueError, match=r"scene.json: key 'n_frames' is missing"):
        io.read_scene(tmp_path / "scene.json")
