import json

import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.calibration import read_calibration, write_calibration

from tests.conftest import make_camera


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(3)
    cams = [make_camera(rng.uniform(-3, 3, 3) + [0, 0, 4], name=f"cam{i:02d}",
                        dist=rng.normal(0, 0.05, 5)) for i in range(3)]
    write_calibration(tmp_path / "calibration.json", cams)
    back = read_calibration(tmp_path / "calibration.json")
    assert [c.name for c in back] == [c.name for c in cams]
    for a, b in zip(cams, back):
        for f in ("K", "dist", "R", "t"):
            assert np.array_equal(getattr(a, f), getattr(b, f)), f
        assert (a.width, a.height) == (b.width, b.height)


def _write(tmp_path, data):
    p = tmp_path / "calibration.json"
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return p


def _good():
    return {"cameras": [{"name": "cam00", "width": 64, "height": 48, "K": [[50, 0, 31.5], [0, 50, 23.5], [0, 0, 1]],
                         "dist": [0, 0, 0, 0, 0], "R": np.eye(3).tolist(), "t": [0, 0, 2]}], "units": "m"}


def _bad(field, value):
    d = _good()
    if value is KeyError:
        del d["cameras"][0][field]
    else:
        d["cameras"][0][field] = value
    return d


@pytest.mark.parametrize(
    "data, match",
    [
        ('{"cameras": [', "not valid JSON"),
        ({"cams": []}, "'cameras' list"),
        ({"cameras": []}, "'cameras' is empty"),
        (_bad("K", KeyError), r"camera #0 \('cam00'\): missing field 'K'"),
        (_bad("K", [[1, 0], [0, 1]]), r"'cam00'.*field 'K' must have shape \(3, 3\)"),
        (_bad("R", [[1, 0, 0], [0, 1, 0], [0, 0, "x"]]), "field 'R' is not a numeric array"),
        (_bad("t", [0, 0, float("nan")]), "field 't' contains NaN or inf"),
        (_bad("R", [[1, 0, 0], [0, 1, 0], [0, 0, -1]]), "'cam00'.*R is not a rotation"),
        (_bad("K", [[0, 0, 1], [0, 50, 1], [0, 0, 1]]), "'cam00'.*K is not invertible"),
        (_bad("dist", [0, 0]), "field 'dist' must have shape"),
        (_bad("width", -3), "field 'width' must be a positive integer"),
        (_bad("name", KeyError), "missing or empty field 'name'"),
        ({**_good(), "units": "mm"}, "units must be 'm'"),
    ],
)
def test_malformed_calibration_names_file_camera_field(tmp_path, data, match):
    p = _write(tmp_path, data)
    with pytest.raises(InputError, match=match) as info:
        read_calibration(p)
    assert str(p) in str(info.value)


def test_duplicate_names_refused(tmp_path):
    d = _good()
    d["cameras"].append(dict(d["cameras"][0]))
    with pytest.raises(InputError, match="duplicate camera name 'cam00'"):
        read_calibration(_write(tmp_path, d))


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_calibration(tmp_path / "nope.json")
