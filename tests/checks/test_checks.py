import dataclasses

import numpy as np
import pytest
from mvtrack.checks import check_array, check_positive, config_from_dict, config_to_dict


def test_check_array_converts_and_checks():
    out = check_array([[1, 2, 3]], "pts", shape=(None, 3))
    assert out.dtype == np.float64 and out.shape == (1, 3)
    with pytest.raises(ValueError, match=r"pts: expected shape \(\*, 3\), got \(2, 2\)"):
        check_array(np.zeros((2, 2)), "pts", shape=(None, 3))
    with pytest.raises(ValueError, match="pts: contains 1 non-finite"):
        check_array([0.0, np.inf], "pts")
    with pytest.raises(ValueError, match="faces: expected an integer array"):
        check_array(np.zeros((2, 3)) + 0.5, "faces", dtype=np.int64)
    with pytest.raises(ValueError, match="mask: expected a bool array"):
        check_array(np.zeros(3), "mask", dtype=bool)


def test_check_positive():
    check_positive(1, "x")
    check_positive(0, "x", allow_zero=True)
    for bad in (0, -1, float("nan"), "3", True):
        with pytest.raises(ValueError, match="x:"):
            check_positive(bad, "x")


@dataclasses.dataclass(frozen=True)
class Inner:
    a: int = 1


@dataclasses.dataclass(frozen=True)
class Outer:
    size: tuple = (1, 2)
    inner: Inner = dataclasses.field(default_factory=Inner)


def test_config_round_trip_and_unknown_keys():
    cfg = Outer(size=(3, 4), inner=Inner(a=7))
    d = config_to_dict(cfg)
    assert d == {"size": [3, 4], "inner": {"a": 7}}
    assert config_from_dict(Outer, d) == cfg
    with pytest.raises(ValueError, match=r"Outer.inner: unknown option\(s\) \['b'\]"):
        config_from_dict(Outer, {"inner": {"b": 1}})
