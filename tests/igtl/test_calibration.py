"""Where the session's calibration comes from: ct register's JSON (LPS), a RAS matrix, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from needlebot.cli import main
from needlebot.core.errors import UserError
from needlebot.igtl.calibration import example_robot_to_lps_mm, from_json, load_calibration


def test_robot_to_lps_from_ct_register_becomes_robot_to_ras(tmp_path) -> None:
    lps = example_robot_to_lps_mm()
    path = tmp_path / "registration.json"
    path.write_text(json.dumps({"robot_to_lps_mm": lps.tolist(), "fre_mm": 0.1}))
    ras = from_json(path)
    assert np.allclose(ras, np.diag([-1.0, -1.0, 1.0, 1.0]) @ lps)
    path.write_text(json.dumps({"robot_to_ras_mm": ras.tolist()}))
    assert np.allclose(from_json(path), ras)
    assert load_calibration(None, None)[1] == "example placement"


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        ({"robot_to_lps_mm": np.diag([2.0, 2.0, 2.0, 1.0]).tolist()}, "not orthonormal"),
        ({"matrix": np.eye(4).tolist()}, "needs a robot_to_lps_mm or robot_to_ras_mm key"),
        ({"robot_to_ras_mm": [[1, 2], [3, 4]]}, "shape (2, 2)"),
    ],
)
def test_a_bad_calibration_file_is_one_line(tmp_path, capsys, content, problem) -> None:
    path = tmp_path / "c.json"
    path.write_text(json.dumps(content))
    with pytest.raises(UserError, match="--calibration"):
        from_json(path)
    assert main(["igtl-session", "--port", "1", "--calibration", str(path)]) == 2
    err = capsys.readouterr().err
    assert problem in err and len(err.strip().splitlines()) == 1
