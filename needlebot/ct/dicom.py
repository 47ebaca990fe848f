"""DICOM CT series: write a volume as one CT Image Storage file per slice (pydicom), and read
any CT series back (pydicom or SimpleITK), in LPS millimetres.

The reader accepts any orientation, either slice order and any spacing: slices are sorted by
their position along the normal of their orientation, and the slice step is measured from the
positions (never taken from SliceThickness). What is not a consistent CT series is refused with
a :class:`UserError` naming the problem.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from needlebot.core.errors import UserError
from needlebot.ct.grid import Grid, Volume

CT_IMAGE_STORAGE = "1.2.840.10008.5.1.4.1.1.2"
#: Stored value = HU - intercept; 12-bit unsigned: -1024 .. 3071 HU (steel saturates).
RESCALE_INTERCEPT = -1024.0
MAX_STORED = 4095
#: Largest tolerated spread of the slice steps and orientations (mm, and cosine units).
_POSITION_TOL_MM = 0.01
_ORIENTATION_TOL = 1e-4


def write_series(
    volume: Volume,
    folder: str | os.PathLike[str],
    *,
    description: str = "needlebot CT",
    seed: int = 0,
) -> Path:
    """Write ``volume`` to ``folder`` (replaced as a whole) as a DICOM CT series, one file per
    slice in the grid's k order; returns the folder."""
    import pydicom
    from pydicom.dataset import FileMetaDataset
    from pydicom.uid import UID, ExplicitVRLittleEndian, generate_uid

    folder = Path(folder)
    grid = volume.grid
    d = np.asarray(grid.direction)
    study, series, frame = (
        str(generate_uid(entropy_srcs=[str(seed), description, x])) for x in "sfr"
    )
    stored = np.clip(np.rint(volume.hu - RESCALE_INTERCEPT), 0, MAX_STORED).astype(np.uint16)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}.{os.getpid()}."))
    try:
        for k in range(grid.shape[0]):
            meta = FileMetaDataset()
            meta.MediaStorageSOPClassUID = UID(CT_IMAGE_STORAGE)
            meta.MediaStorageSOPInstanceUID = generate_uid(entropy_srcs=[series, str(k)])
            meta.TransferSyntaxUID = ExplicitVRLittleEndian
            ds = pydicom.Dataset()
            ds.file_meta = meta
            ds.SOPClassUID = CT_IMAGE_STORAGE
            ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
            ds.Modality = "CT"
            ds.PatientName = "Phantom^Needlebot"
            ds.PatientID = "NEEDLEBOT"
            ds.StudyInstanceUID, ds.SeriesInstanceUID, ds.FrameOfReferenceUID = study, series, frame
            ds.SeriesDescription = description
            ds.SeriesNumber, ds.InstanceNumber = 1, k + 1
            ds.ImagePositionPatient = [f"{x:.6f}" for x in grid.to_lps([0.0, 0.0, k])]
            ds.ImageOrientationPatient = [f"{x:.8f}" for x in (*d[:, 0], *d[:, 1])]
            ds.PixelSpacing = [f"{grid.spacing_mm[1]:.6f}", f"{grid.spacing_mm[0]:.6f}"]
            ds.SliceThickness = f"{grid.spacing_mm[2]:.6f}"
            ds.Rows, ds.Columns = grid.shape[1], grid.shape[2]
            ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
            ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 12, 11, 0
            ds.RescaleIntercept, ds.RescaleSlope, ds.RescaleType = (
                f"{RESCALE_INTERCEPT:g}",
                "1",
                "HU",
            )
            ds.PixelData = stored[k].tobytes()
            ds.save_as(tmp / f"slice_{k:04d}.dcm", enforce_file_format=True)
        if folder.exists():
            shutil.rmtree(folder)
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def _files(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise UserError(f"CT series {folder}: not a folder")
    files = sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))
    if not files:
        raise UserError(f"CT series {folder}: no files")
    return files


def _headers(folder: Path) -> list:  # type: ignore[type-arg]
    import pydicom
    from pydicom.errors import InvalidDicomError

    out = []
    for f in _files(folder):
        try:
            ds = pydicom.dcmread(f)
        except InvalidDicomError:
            raise UserError(f"CT series {folder}: {f.name} is not a DICOM file") from None
        out.append(ds)
    return out


def _check_one_ct_series(folder: Path, headers: list) -> None:  # type: ignore[type-arg]
    for ds in headers:
        sop = str(ds.get("SOPClassUID", ""))
        if ds.get("Modality") != "CT" or sop not in (
            CT_IMAGE_STORAGE,
            "1.2.840.10008.5.1.4.1.1.2.1",
        ):
            raise UserError(
                f"CT series {folder}: not CT (Modality {ds.get('Modality')!r}, SOP class {sop})"
            )
        for key in ("ImagePositionPatient", "ImageOrientationPatient", "PixelSpacing"):
            if key not in ds:
                raise UserError(f"CT series {folder}: a slice has no {key}")
    if len({str(ds.SeriesInstanceUID) for ds in headers}) > 1:
        raise UserError(f"CT series {folder}: more than one SeriesInstanceUID in the folder")
    if len({(int(ds.Rows), int(ds.Columns)) for ds in headers}) > 1:
        raise UserError(f"CT series {folder}: slices of different sizes")


def series_grid(folder: Path, headers: list) -> tuple[Grid, np.ndarray]:  # type: ignore[type-arg]
    """The grid of a series' headers and the order (indices into ``headers``) of its slices."""
    iop = np.array([[float(x) for x in ds.ImageOrientationPatient] for ds in headers])
    if np.max(np.abs(iop - iop[0])) > _ORIENTATION_TOL:
        raise UserError(f"CT series {folder}: slices with different orientations")
    u, v = iop[0, :3], iop[0, 3:]
    if abs(np.linalg.norm(u) - 1) > 1e-3 or abs(np.linalg.norm(v) - 1) > 1e-3 or abs(u @ v) > 1e-3:
        raise UserError(
            f"CT series {folder}: ImageOrientationPatient is not two unit, orthogonal vectors"
        )
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    w = np.cross(u, v)
    spacing = np.array([[float(x) for x in ds.PixelSpacing] for ds in headers])
    if np.max(np.abs(spacing - spacing[0])) > 1e-6:
        raise UserError(f"CT series {folder}: slices with different PixelSpacing")
    pos = np.array([[float(x) for x in ds.ImagePositionPatient] for ds in headers])
    order = np.argsort(pos @ w, kind="stable")
    pos = pos[order]
    if len(pos) > 1:
        steps = np.diff(pos, axis=0)
        along = steps @ w
        if np.min(along) < _POSITION_TOL_MM:
            raise UserError(f"CT series {folder}: two slices at the same position")
        if (
            np.max(np.abs(along - along.mean())) > _POSITION_TOL_MM
            or np.max(np.linalg.norm(steps - np.outer(along, w), axis=1)) > _POSITION_TOL_MM
        ):
            raise UserError(
                f"CT series {folder}: slice positions are not evenly spaced along the normal "
                f"(steps {along.min():.3f}-{along.max():.3f} mm)"
            )
        step = float(along.mean())
    else:
        step = float(headers[0].get("SliceThickness", 1.0))
    row_mm, col_mm = spacing[0]  # DICOM: between rows, between columns
    n = (len(headers), int(headers[0].Rows), int(headers[0].Columns))
    return Grid.make(pos[0], np.column_stack([u, v, w]), (col_mm, row_mm, step), n), order


def read_series(folder: str | os.PathLike[str], reader: str = "pydicom") -> Volume:
    """Read a CT series folder into a :class:`Volume` (HU on its LPS grid). ``reader`` is
    ``"pydicom"`` (headers and pixels) or ``"sitk"`` (SimpleITK's series reader for the pixels
    and grid, after the same header checks)."""
    folder = Path(folder)
    headers = _headers(folder)
    _check_one_ct_series(folder, headers)
    grid, order = series_grid(folder, headers)
    if reader == "sitk":
        return _read_sitk(folder, grid)
    if reader != "pydicom":
        raise UserError(f"unknown DICOM reader {reader!r}: pydicom or sitk")
    hu = np.empty(grid.shape, dtype=np.float32)
    for k, idx in enumerate(order):
        ds = headers[idx]
        slope = float(ds.get("RescaleSlope", 1.0))
        intercept = float(ds.get("RescaleIntercept", 0.0))
        hu[k] = ds.pixel_array.astype(np.float32) * np.float32(slope) + np.float32(intercept)
    return Volume(hu, grid)


def _read_sitk(folder: Path, grid: Grid) -> Volume:
    import SimpleITK as sitk

    names = sitk.ImageSeriesReader.GetGDCMSeriesFileNames(str(folder))
    if len(names) != grid.shape[0]:
        raise UserError(
            f"CT series {folder}: SimpleITK finds {len(names)} slices, the headers {grid.shape[0]}"
        )
    image = sitk.ReadImage(names, sitk.sitkFloat32)
    direction = np.array(image.GetDirection()).reshape(3, 3)
    g = Grid.make(image.GetOrigin(), direction, image.GetSpacing(), image.GetSize()[::-1])
    if np.max(np.abs(np.asarray(g.origin_mm) - grid.origin_mm)) > 1e-3 or not np.allclose(
        np.asarray(g.direction), np.asarray(grid.direction), atol=1e-4
    ):
        raise UserError(f"CT series {folder}: SimpleITK's geometry differs from the headers'")
    return Volume(sitk.GetArrayFromImage(image), g)
