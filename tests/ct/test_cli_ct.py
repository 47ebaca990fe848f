"""``needlebot ct``: exit statuses, one-line errors, the JSON interface, an end-to-end target."""

from __future__ import annotations

import json

import numpy as np
import pydicom
import pytest

from needlebot.cli import main
from needlebot.ct.dicom import write_series


@pytest.fixture(scope="module")
def coarse_series(tmp_path_factory, scene, noiseless_volume, noiseless_params):
    folder = tmp_path_factory.mktemp("ctcli")
    write_series(noiseless_volume, folder / "ct")
    (folder / "truth.json").write_text(json.dumps(scene.truth(noiseless_params)))
    return folder


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    return err


def test_register_json_interface(coarse_series, capsys):
    assert main(["ct", "register", str(coarse_series / "ct"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert np.asarray(out["robot_to_lps_mm"]).shape == (4, 4)
    assert out["fre_mm"] < 0.05 and out["tre_predicted_mm"] < 0.05
    assert [f["name"] for f in out["fiducials"]] == [f"F{i}" for i in range(1, 8)]
    assert all(len(f["lps_mm"]) == 3 and f["residual_mm"] >= 0 for f in out["fiducials"])


def test_register_refuses_a_series_that_is_not_ct(tmp_path, small_volume, capsys):
    folder = write_series(small_volume, tmp_path / "mr")
    for f in folder.iterdir():
        ds = pydicom.dcmread(f)
        ds.Modality = "MR"
        ds.save_as(f)
    assert main(["ct", "register", str(folder)]) == 2
    assert "not CT" in _one_line_error(capsys)


def test_register_refuses_a_scan_without_fiducials(tmp_path, small_volume, capsys):
    from needlebot.ct.grid import Volume

    folder = write_series(
        Volume(np.full(small_volume.hu.shape, -1000.0, np.float32), small_volume.grid),
        tmp_path / "air",
    )
    assert main(["ct", "register", str(folder)]) == 2
    assert "at least 3" in _one_line_error(capsys)


def test_phantom_refuses_a_bad_spacing(tmp_path, capsys):
    assert main(["ct", "phantom", str(tmp_path / "p"), "--spacing-mm=0.78,0,1"]) == 2
    assert "--spacing-mm" in _one_line_error(capsys)


def test_target_out_of_reach_names_the_image_point_and_the_limit(coarse_series, scene, capsys):
    far = scene.lesion_lps_mm + 40.0 * scene.robot_to_lps_mm[:3, 0]  # 40 mm along robot x
    arg = ",".join(f"{v:.3f}" for v in far)
    assert (
        main(
            [
                "ct",
                "target",
                str(coarse_series / "ct"),
                f"--target-lps={arg}",
                "--controller",
                "pid",
            ]
        )
        == 2
    )
    err = _one_line_error(capsys)
    assert "LPS" in err and "unreachable" in err and "travel" in err


def test_target_with_truth_reports_the_error_budget(coarse_series, scene, tmp_path, capsys):
    arg = ",".join(f"{v:.4f}" for v in scene.lesion_lps_mm)
    argv = [
        "ct",
        "target",
        str(coarse_series / "ct"),
        f"--target-lps={arg}",
        "--controller",
        "pid",
        "--truth",
        str(coarse_series / "truth.json"),
        "--out",
        str(tmp_path / "run"),
        "--json",
    ]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    for key in (
        "robot_to_lps_mm",
        "fre_mm",
        "tre_predicted_mm",
        "fiducials",
        "target_lps_mm",
        "tip_robot_m",
        "tip_lps_mm",
        "error_true_mm",
        "error_image_mm",
        "error_parts_mm",
    ):
        assert key in out
    assert set(out["error_parts_mm"]) == {"registration", "control", "imaging"}
    assert out["error_true_mm"] < 0.6
    assert abs(out["error_image_mm"] - out["error_true_mm"]) < 1.5  # coarse 2 mm slices
    assert np.linalg.norm(np.subtract(out["tip_lps_mm"], out["target_lps_mm"])) < 0.6
    assert len(list((tmp_path / "run" / "confirm").iterdir())) == out["confirm_shape"][0]
    assert json.loads((tmp_path / "run" / "target.json").read_text())["fre_mm"] == out["fre_mm"]
