"""Files for densities and point sets: edgeparts ``.npz``, Nuklei TXT and XML, and PLY.

- :mod:`edgeparts.io.files`: atomic writes and the generic versioned ``.npz`` container
  (:func:`write_npz_atomic`, :func:`read_npz`, :func:`check_npz_array`, :func:`read_header`).
- :mod:`edgeparts.io.densities`: :func:`save_density` and :func:`load_density`, built on it.
- :mod:`edgeparts.io.model_files`: object models, libraries and part dictionaries
  (:func:`save_model`, :func:`load_model`, :func:`save_library`, :func:`load_library`,
  :func:`load_models`, :func:`save_dictionary`, :func:`load_dictionary`).
- :mod:`edgeparts.io.nuklei`: Nuklei TXT and XML import and export, in metres or millimetres.
- :mod:`edgeparts.io.ply`: PLY export, and PLY read in every encoding (point clouds,
  meshes' vertices, any element).
- :mod:`edgeparts.io.meshes`: triangle meshes from PLY, STL, OBJ, COLLADA (optional
  trimesh) and URDF files, with ``package://`` URIs resolved through a package path.
- :mod:`edgeparts.io.pose_export`: poses (grasps) as CSV, JSON and ``geometry_msgs/PoseArray``
  in ROS 1 and ROS 2 bags.
- :mod:`edgeparts.io.density_export`: a density in any of them, Nuklei's or PLY
  (:func:`export_density`, :func:`export_format`).
- :mod:`edgeparts.io.grasps`: the grasps file of ``edgeparts transfer`` (:func:`save_grasps`,
  :func:`load_grasps`).
- :mod:`edgeparts.io.visual`: an object's visual density from a model, density or PLY file
  (:func:`load_visual`).
- :mod:`edgeparts.io.images`: image files (:func:`read_image`, :func:`encode_png`).
- :mod:`edgeparts.io.describe`: what a file holds, as text, from its header
  (:func:`describe_file`, ``edgeparts info``).

Every writer is atomic: it writes a temporary file next to the target, flushes and fsyncs
it, then renames it over the target with :func:`os.replace`. A failed write leaves no partial
file and no temporary file behind, and an existing file stays as it was. Every reader
validates what it reads and raises :class:`~edgeparts.errors.FileFormatError` with a one-line
message that names the file and what is wrong.
"""

from edgeparts.io.densities import DENSITY_SCHEMA, DENSITY_VERSION, load_density, save_density
from edgeparts.io.density_export import (
    EXPORT_FORMATS,
    DensityFormat,
    export_density,
    export_format,
)
from edgeparts.io.describe import DESCRIBED_SCHEMAS, describe_file
from edgeparts.io.files import check_npz_array, read_header, read_npz, write_npz_atomic
from edgeparts.io.grasps import GRASPS_SCHEMA, GRASPS_VERSION, load_grasps, save_grasps
from edgeparts.io.images import encode_png, read_image
from edgeparts.io.meshes import (
    MESH_SUFFIXES,
    TriangleMesh,
    package_search_path,
    read_mesh,
    read_ply_mesh,
    read_stl,
    read_urdf_mesh,
    resolve_package_uri,
)
from edgeparts.io.model_files import (
    DICTIONARY_SCHEMA,
    DICTIONARY_VERSION,
    LIBRARY_SCHEMA,
    LIBRARY_VERSION,
    MODEL_SCHEMA,
    MODEL_VERSION,
    load_dictionary,
    load_library,
    load_model,
    load_models,
    save_dictionary,
    save_library,
    save_model,
)
from edgeparts.io.nuklei import (
    LengthUnit,
    export_nuklei_txt,
    export_nuklei_xml,
    import_nuklei_txt,
    import_nuklei_xml,
)
from edgeparts.io.ply import (
    PlyList,
    export_density_ply,
    export_ply,
    read_ply,
    read_ply_elements,
    read_ply_points,
)
from edgeparts.io.pose_export import (
    DEFAULT_POSE_TOPIC,
    POSES_SCHEMA,
    POSES_VERSION,
    PoseFormat,
    PoseList,
    export_poses,
    relative_weights,
)
from edgeparts.io.visual import load_visual

__all__ = [
    "DEFAULT_POSE_TOPIC",
    "DENSITY_SCHEMA",
    "DENSITY_VERSION",
    "DESCRIBED_SCHEMAS",
    "DICTIONARY_SCHEMA",
    "DICTIONARY_VERSION",
    "EXPORT_FORMATS",
    "GRASPS_SCHEMA",
    "GRASPS_VERSION",
    "LIBRARY_SCHEMA",
    "LIBRARY_VERSION",
    "MESH_SUFFIXES",
    "MODEL_SCHEMA",
    "MODEL_VERSION",
    "POSES_SCHEMA",
    "POSES_VERSION",
    "DensityFormat",
    "LengthUnit",
    "PlyList",
    "PoseFormat",
    "PoseList",
    "TriangleMesh",
    "check_npz_array",
    "describe_file",
    "encode_png",
    "export_density",
    "export_density_ply",
    "export_format",
    "export_nuklei_txt",
    "export_nuklei_xml",
    "export_ply",
    "export_poses",
    "import_nuklei_txt",
    "import_nuklei_xml",
    "load_density",
    "load_dictionary",
    "load_grasps",
    "load_library",
    "load_model",
    "load_models",
    "load_visual",
    "package_search_path",
    "read_header",
    "read_image",
    "read_mesh",
    "read_npz",
    "read_ply",
    "read_ply_elements",
    "read_ply_mesh",
    "read_ply_points",
    "read_stl",
    "read_urdf_mesh",
    "relative_weights",
    "resolve_package_uri",
    "save_density",
    "save_dictionary",
    "save_grasps",
    "save_library",
    "save_model",
    "write_npz_atomic",
]
