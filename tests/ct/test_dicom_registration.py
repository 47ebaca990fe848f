"""Real DICOM series: written, read back by pydicom and by SimpleITK, and registered; a series
written by another program (plain pydicom, oblique, reversed slice order, other spacing)."""

from __future__ import annotations

import numpy as np
import pydicom
import pytest
from pydicom.dataset import FileMetaDataset
from pydicom.uid import ImplicitVRLittleEndian, generate_uid

from needlebot.core.errors import UserError
from needlebot.ct import rigid
from needlebot.ct.dicom import read_series, write_series
from needlebot.ct.markers import MARKERS_ROBOT_MM, WORKSPACE_CENTRE_MM
from needlebot.ct.phantom import render_planning
from needlebot.ct.register import register_volume


def _recovery_mm(reg, scene) -> float:
    pts = np.vstack([MARKERS_ROBOT_MM, WORKSPACE_CENTRE_MM])
    return rigid.discrepancy_mm(reg.robot_to_lps_mm, scene.robot_to_lps_mm, pts)


def test_noiseless_coarse_series_registers_within_20_micrometres(tmp_path, scene, noiseless_volume):
    folder = write_series(noiseless_volume, tmp_path / "ct")
    for reader in ("pydicom", "sitk"):
        volume = read_series(folder, reader)
        assert volume.grid.shape == noiseless_volume.grid.shape
        assert np.allclose(volume.grid.origin_mm, noiseless_volume.grid.origin_mm, atol=1e-5)
        reg = register_volume(volume)
        assert reg.names == ("F1", "F2", "F3", "F4", "F5", "F6", "F7")
        assert _recovery_mm(reg, scene) < 0.02


@pytest.mark.slow
def test_noiseless_default_series_registers_within_a_micrometre(tmp_path, noiseless_params):
    from needlebot.ct.phantom import planning_grid, random_scene

    scene = random_scene(7, noiseless_params)
    volume = render_planning(scene, planning_grid(scene), noiseless_params)
    reg = register_volume(read_series(write_series(volume, tmp_path / "ct")))
    assert _recovery_mm(reg, scene) < 1e-3


def test_both_readers_give_the_same_hu_and_grid(tmp_path, small_volume):
    folder = write_series(small_volume, tmp_path / "ct")
    a, b = read_series(folder, "pydicom"), read_series(folder, "sitk")
    for v in (a, b):
        assert v.grid.shape == small_volume.grid.shape
        assert np.allclose(v.grid.axes, small_volume.grid.axes, atol=1e-6)
        assert np.allclose(v.grid.origin_mm, small_volume.grid.origin_mm, atol=1e-5)
    assert np.array_equal(a.hu, b.hu)
    assert np.max(np.abs(a.hu - np.rint(small_volume.hu))) <= 1.0


def _write_other_program(volume, folder) -> None:
    """Another writer: signed 16-bit, slope 2 / intercept -1000, implicit VR, slices written
    in reverse order with shuffled file names, no SliceThickness."""
    folder.mkdir()
    grid = volume.grid
    d = np.asarray(grid.direction)
    series, study = generate_uid(), generate_uid()
    rng = np.random.default_rng(3)
    names = rng.permutation(grid.shape[0])
    stored = np.rint((volume.hu + 1000.0) / 2.0).astype(np.int16)
    for k in reversed(range(grid.shape[0])):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.2"
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ImplicitVRLittleEndian
        ds = pydicom.Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = (
            meta.MediaStorageSOPClassUID,
            meta.MediaStorageSOPInstanceUID,
        )
        ds.Modality, ds.PatientID = "CT", "OTHER"
        ds.StudyInstanceUID, ds.SeriesInstanceUID = study, series
        ds.InstanceNumber = grid.shape[0] - k
        ds.ImagePositionPatient = list(grid.to_lps([0.0, 0.0, float(k)]))
        ds.ImageOrientationPatient = [*d[:, 0], *d[:, 1]]
        ds.PixelSpacing = [grid.spacing_mm[1], grid.spacing_mm[0]]
        ds.Rows, ds.Columns = grid.shape[1], grid.shape[2]
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
        ds.RescaleSlope, ds.RescaleIntercept = 2, -1000
        ds.PixelData = stored[k].tobytes()
        ds.save_as(folder / f"IM{names[k]:05d}", enforce_file_format=True)


def test_another_writers_reversed_oblique_series_reads_back_on_its_grid(tmp_path, small_volume):
    _write_other_program(small_volume, tmp_path / "other")
    g = small_volume.grid
    for reader in ("pydicom", "sitk"):
        read = read_series(tmp_path / "other", reader)
        assert read.grid.shape == g.shape
        assert np.allclose(read.grid.axes, g.axes, atol=1e-6)
        # stored as (HU + 1000) / 2 rounded: back within one stored step
        assert np.max(np.abs(read.hu - small_volume.hu)) <= 1.0 + 1e-3


def test_a_slice_axis_against_u_cross_v_is_sorted(tmp_path, small_volume):
    from needlebot.ct.grid import Grid, Volume

    g = small_volume.grid
    d = np.asarray(g.direction) @ np.diag([1.0, 1.0, -1.0])
    flipped = Grid.make(g.to_lps([0, 0, g.shape[0] - 1]), d, g.spacing_mm, g.shape)
    vol = Volume(small_volume.hu[::-1].copy(), flipped)
    _write_other_program(vol, tmp_path / "flip")
    read = read_series(tmp_path / "flip")
    assert np.allclose(read.grid.axes, g.axes, atol=1e-6)
    assert np.allclose(read.grid.origin_mm, g.origin_mm, atol=1e-4)
    assert np.max(np.abs(read.hu - small_volume.hu)) <= 1.0 + 1e-3


@pytest.mark.slow
def test_oblique_reversed_series_from_another_writer_registers_the_same(
    tmp_path, scene, noiseless_params, grid_for_markers
):
    # oblique: the grid turned 25 deg about one axis and 10 about another; its slice axis w
    # points against u x v, so the files' natural order is the reverse of the sorted one
    turn = rigid.rotation_xyz_deg([25.0, -10.0, 0.0])
    direction = turn @ np.diag([1.0, 1.0, -1.0])
    grid = grid_for_markers(scene, direction, (1.6, 1.5, 2.2))
    volume = render_planning(scene, grid, noiseless_params)
    _write_other_program(volume, tmp_path / "other")
    for reader in ("pydicom", "sitk"):
        read = read_series(tmp_path / "other", reader)
        w = np.asarray(read.grid.direction)[:, 2]
        assert np.allclose(w, np.cross(direction[:, 0], direction[:, 1]), atol=1e-6)
        reg = register_volume(read)
        assert _recovery_mm(reg, scene) < 0.02


def test_not_ct_is_refused(tmp_path, small_volume):
    folder = write_series(small_volume, tmp_path / "ct")
    first = sorted(folder.iterdir())[0]
    ds = pydicom.dcmread(first)
    ds.Modality = "MR"
    ds.save_as(first)
    with pytest.raises(UserError, match="not CT"):
        read_series(folder)


def test_uneven_slices_are_refused(tmp_path, small_volume):
    folder = write_series(small_volume, tmp_path / "ct")
    files = sorted(folder.iterdir())
    ds = pydicom.dcmread(files[5])
    pos = np.array([float(x) for x in ds.ImagePositionPatient])
    ds.ImagePositionPatient = list(pos + 0.4 * np.asarray(small_volume.grid.direction)[:, 2])
    ds.save_as(files[5])
    with pytest.raises(UserError, match="evenly spaced"):
        read_series(folder)


def test_a_folder_without_dicom_is_refused(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "a.txt").write_text("hello")
    with pytest.raises(UserError, match="not a DICOM file"):
        read_series(tmp_path / "x")
