"""Reading volumes from files: the formats scientists have on their disks.

`load(path, ...)` returns a `VolumeFile` (one volume or a 4D series of steps) or a
`MeshFile` (an unstructured grid, rendered by cube3.mesh). Every load error is a
`VolumeFileError` whose message starts with the file and says what is wrong with it.

| what                                       | read by                                   | module          |
|--------------------------------------------|-------------------------------------------|-----------------|
| .vti .vtk .vtr .nrrd .nhdr .mha .mhd       | pyvista / VTK readers                     | `vtk_formats`   |
| .nii .nii.gz (3D, or 4D = a time series)   | nibabel                                   | `nifti`         |
| a DICOM series folder (or one .dcm file)   | pydicom (sorted along the slice normal)   | `dicom`         |
| multi-page TIFF; numbered PNG/TIFF/EXR     | OpenImageIO (one image = one z slice)     | `image_stack`   |
| raw bytes with dims/dtype/spacing          | numpy                                     | `raw`           |
| a folder (or glob) of volume files         | each of the above, one file per time step | `dispatch`      |
| .vtu, or .vtk holding an unstructured grid | a MeshFile (pyvista grid)                 | `mesh_file`     |

`dispatch` holds `load` / `read_volume` and picks the reader for a path (extension, content,
pattern, folder, 4D series); `types` holds VolumeFile, MeshFile, VolumeFileError and the
checks every reader applies to its array (dtype, spacing / origin, labels); `cli_parse` the
CLI's --dims / --spacing parsers. None of them imports cube3._core; each format's library is
imported when a file of that format is read.

Conventions (docs/conventions.md): arrays are (nz, ny, nx), x fastest; voxel (i, j, k) at
origin + spacing * (i, j, k). Image slices are flipped so that image row 0 is the largest y,
as VTK's image readers do, so a front view (looking down -z, y up) shows the slice upright.
Orientation (cube3.orientation): a VolumeFile keeps the file's direction matrix beside spacing
and origin, in RAS world space for patient data (patient_frame "RAS"): NIfTI's sform/qform
(nibabel's rule: the sform when its code is set), DICOM's ImageOrientationPatient and slice
positions (LPS), NRRD's space / space directions / space origin (read by pynrrd), MetaImage's
TransformMatrix / Offset (LPS) and vtkImageData's direction matrix (.vti, no patient frame).
Grids stay in voxel order: nothing is resampled.
"""
from __future__ import annotations

from collections.abc import Sequence

# The format tables (*_EXTS, RAW_DTYPES, NRRD_*, LABEL_NAME) stay public names of cube3.io,
# as they were, though not in __all__.
from .cli_parse import parse_dims, parse_vec3
from .dispatch import VOLUME_EXTS, load, read_volume, read_volume_file  # noqa: F401
from .image_stack import IMAGE_EXTS  # noqa: F401
from .mesh_file import MESH_EXTS, is_mesh_file  # noqa: F401
from .nifti import NIFTI_EXTS  # noqa: F401
from .raw import RAW_DTYPES, RAW_EXTS, RawLayout  # noqa: F401
from .types import LABEL_NAME, MeshFile, VolumeFile, VolumeFileError, label_values  # noqa: F401
from .vtk_formats import NRRD_ENCODINGS, NRRD_TYPES, VTK_EXTS  # noqa: F401

__all__: Sequence[str] = ("MeshFile", "RawLayout", "VolumeFile", "VolumeFileError", "is_mesh_file", "label_values",
                          "load", "parse_dims", "parse_vec3", "read_volume", "read_volume_file")
