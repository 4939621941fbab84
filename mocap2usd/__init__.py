"""mocap2usd: Acclaim ASF/AMC and BVH motion capture to OpenUSD UsdSkel takes, and retimed and
edited layers over them.

Public API (the conventions are in :mod:`mocap2usd.conventions`)::

    skel = mocap2usd.read_asf("07.asf")            # Skeleton, angles in radians
    motion = mocap2usd.read_amc("07_05.amc", skel)  # Motion: (frames, channels) arrays
    pose = mocap2usd.forward_kinematics(motion)     # Pose: (F, B, 3) starts/ends, ...
    result = mocap2usd.convert("07.asf", "07_05.amc", "07_05.usdc")   # ConvertResult
    findings = mocap2usd.validate_file("07_05.usdc")
"""

from ._version import __version__
from .amc import read_amc
from .asf import read_asf
from .batch import BatchReport, batch
from .bvh import read_bvh
from .convert import ConvertResult, convert
from .edit import EditResult, edit
from .errors import ConversionError, ParseError, UsageError
from .export import ExportResult, export_amc, export_bvh
from .inspection import inspect_take
from .kinematics import Pose, forward_kinematics
from .model import Bone, Motion, Skeleton
from .options import ConvertOptions
from .preview import PreviewResult, preview
from .retarget import RetargetResult, retarget
from .retime import RetimeResult, retime
from .validate import Finding, validate_file, validate_stage

__all__ = ["read_asf", "read_amc", "forward_kinematics", "Pose", "convert", "ConvertOptions",
           "ConvertResult", "retime", "RetimeResult", "batch", "BatchReport", "inspect_take",
           "preview", "PreviewResult", "validate_file", "validate_stage", "Finding",
           "export_bvh", "export_amc", "ExportResult", "read_bvh", "edit", "EditResult",
           "retarget", "RetargetResult",
           "ParseError", "ConversionError", "UsageError", "Skeleton", "Motion", "Bone",
           "__version__"]
