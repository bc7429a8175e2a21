"""Motion-capture readers: C3D, BVH and CMU AMC/ASF files into probseg's formats.

Each reader returns ``(data, columns, dt)``: a ``(T, D)`` float64 array with
NaN where the file has no valid sample, one name per column, and the sampling
period in seconds. :func:`import_files` turns files of one kind into a folder
of labelled recordings (:mod:`probseg.recordings`), applying the missing-sample
policy of :mod:`probseg.gaps` and the segment labels found beside each file;
``python -m probseg import`` is its command line.

Readers
-------
:func:`read_c3d`
    marker positions (``NAME_x, NAME_y, NAME_z``), with the ``c3d`` package;
:func:`read_bvh`
    joint channels (``JOINT_Zrotation``, ...) or joint positions by forward
    kinematics (``JOINT_x``, ...);
:func:`read_amc`
    joint angles of a CMU AMC file with its ASF skeleton (``BONE_rx``, ...).
"""

from probseg.mocap.amc import parse_amc, parse_asf, read_amc
from probseg.mocap.bvh import parse_bvh, read_bvh
from probseg.mocap.c3d import c3d_info, read_c3d
from probseg.mocap.importer import import_files
from probseg.mocap.labels import find_labels, read_labels

__all__ = [
    "import_files",
    "read_labels",
    "find_labels",
    "read_c3d",
    "c3d_info",
    "read_bvh",
    "parse_bvh",
    "read_amc",
    "parse_asf",
    "parse_amc",
]
